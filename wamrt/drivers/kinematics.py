"""WAM forward kinematics from libbarrett's standard DH table (wam-model.md §1).

``T(i-1→i) = Rz(θi)·Tz(di)·Tx(ai)·Rx(αi)``; frame 0 at the shoulder centre, z up. Pure functions of the
joint angles; the WAM driver's IK and the safety module's speed monitor build on them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wamrt.drivers.puck.units import Model
from wamrt.drivers.wam_params import arm_params

Array = NDArray[np.float64]


def dh_table(model: Model) -> Array:
    return arm_params(model).dh


def link_transform(theta: float, a: float, alpha: float, d: float) -> Array:
    """One standard-DH link transform (§1.1)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1.0]]
    )


def frames(q: Array, model: Model = "wam7w") -> list[Array]:
    """Base-frame poses of frames 1..n for joint angles *q*."""
    out, t = [], np.eye(4)
    for theta, (a, alpha, d) in zip(q, dh_table(model), strict=False):
        t = t @ link_transform(theta, a, alpha, d)
        out.append(t)
    return out


def tool_position(q: Array, model: Model = "wam7w") -> Array:
    return frames(q, model)[-1][:3, 3]


def elbow_points(q: Array, model: Model = "wam7w", beyond: float = 0.35) -> tuple[Array, Array]:
    """The elbow and a point *beyond* m along the forearm: where the safety module measures speed (§2.4)."""
    f = frames(np.asarray(q)[:4], "wam4")
    elbow = f[2][:3, 3]  # frame 3 origin: the elbow joint
    forearm = f[3]
    return elbow, forearm[:3, 3] + beyond * forearm[:3, 2]
