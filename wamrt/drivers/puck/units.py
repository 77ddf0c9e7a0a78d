"""Units of the puck protocol and libbarrett's motor ↔ joint transforms (puck-protocol.md §7, §9.2).

Positions travel as encoder counts (CTS per motor revolution), torques as puck units (IPNM per N·m of
motor torque), safety-module velocities as Q4.12 m/s. Joint ↔ motor coupling is the per-model matrix
``j2mp``; everything else follows from it (§7.2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from wamrt.drivers.puck.frames import TORQUE_SATURATION

Model = Literal["wam7w", "wam7g", "wam4"]
Array = NDArray[np.float64]

_LOWER = np.array(
    [[-42.0, 0, 0, 0], [0, 28.25, -16.8155, 0], [0, -28.25, -16.8155, 0], [0, 0, 0, -18.0]]
)  # shoulder differential (motors 2, 3) and elbow (§7.2)


def j2mp(model: Model) -> Array:
    """Joint angle → motor angle matrix of a WAM model (libbarrett's config, §7.2)."""
    if model == "wam4":
        return _LOWER.copy()
    m = np.zeros((7, 7))
    m[:4, :4] = _LOWER
    if model == "wam7w":  # wrist differential on motors 5, 6
        m[4:6, 4:6] = [[9.7, -9.7], [9.7, 9.7]]
        m[6, 6] = -14.93
    elif model == "wam7g":  # gimbals: no differential
        m[4, 4], m[5, 5], m[6, 6] = 9.7, -6.2, 10.7
    else:
        raise ValueError(f"unknown WAM model {model!r} (wam7w, wam7g, wam4)")
    return m


def dof(model: Model) -> int:
    return 4 if model == "wam4" else 7


@dataclass(frozen=True)
class Transforms:
    """All of §7.2 for one arm: j2mp, m2jp, j2mt, and the puck-unit versions j2pp, p2jp, j2pt."""

    j2mp: Array
    m2jp: Array
    j2mt: Array
    j2pp: Array
    p2jp: Array
    j2pt: Array

    @classmethod
    def for_arm(cls, model: Model, cts: Array | float = 4096.0, ipnm: Array | None = None) -> Transforms:
        jm = j2mp(model)
        n = jm.shape[0]
        cts_v = np.broadcast_to(np.asarray(cts, dtype=float), (n,))
        ipnm_v = np.asarray(ipnm if ipnm is not None else default_ipnm(model), dtype=float)
        m2jp = np.linalg.inv(jm)
        j2mt = m2jp.T  # joint torque → motor torque
        return cls(
            j2mp=jm,
            m2jp=m2jp,
            j2mt=j2mt,
            j2pp=np.diag(cts_v / (2 * np.pi)) @ jm,
            p2jp=m2jp @ np.diag(2 * np.pi / cts_v),
            j2pt=np.diag(ipnm_v) @ j2mt,
        )

    def joint_to_counts(self, jp: Array) -> NDArray[np.int64]:
        """Joint angles (rad) → puck counts, floored as libbarrett's rad2counts."""
        return np.floor(self.j2pp @ jp).astype(np.int64)

    def counts_to_joint(self, counts: NDArray[np.int64] | Array) -> Array:
        return self.p2jp @ np.asarray(counts, dtype=float)

    def joint_to_puck_torque(self, jt: Array) -> NDArray[np.int64]:
        """Joint torques (N·m) → puck units, saturated to ±8191 then floored (§7.2)."""
        pt = np.clip(self.j2pt @ jt, -TORQUE_SATURATION, TORQUE_SATURATION)
        return np.floor(pt).astype(np.int64)

    def puck_torque_to_joint(self, pt: Array) -> Array:
        """Puck units → joint torques (the inverse of j2pt, for plants and monitors)."""
        return np.linalg.solve(self.j2pt, np.asarray(pt, dtype=float))


def default_ipnm(model: Model) -> Array:
    """Factory IPNM per puck (btutil defaults, §7.1)."""
    full = np.array([2700, 2700, 2700, 2700, 6500, 6500, 17474], dtype=float)
    return full[: dof(model)]


# Safety-module velocities: m/s in Q4.12 fixed point (§9.2).
Q412 = 4096


def velocity_to_q412(v: float) -> int:
    return round(v * Q412)


def q412_to_velocity(value: int) -> float:
    return value / Q412
