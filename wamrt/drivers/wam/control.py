"""Pure control functions of the WAM driver (docs/design.md §4-5, docs/wam-model.md §2.3-2.7).

One 2 ms cycle (docs/design.md §5): filter the joint velocity (:func:`filter_velocity`), advance the joint
reference with the second-order attractor of eq. 1, ``p̈ = Kp·(g − p) − Kd·ṗ`` (:func:`attractor_step`),
``g`` the tool-down IK solution of the latest directional point (:func:`goal_from_point`), then joint PD
plus gravity compensation (:func:`joint_torques`). Moves to a joint pose use a trapezoidal profile
(:func:`trapezoid`, :func:`sample`). No hidden state: every function takes its state and returns the new
one. Per-joint arrays have length n (7, or 4 for wam4) and broadcast over leading dimensions. The WAM's
numbers, libbarrett's gains among them, come from :mod:`wamrt.arm.params`.

The numpy functions are the reference. The ``*_floats`` functions are their one-pose forms over Python
floats, for the 2 ms loop: the same arithmetic in the same order (so the same results, to rounding), about
ten times cheaper than numpy for 7 joints, where numpy's per-call overhead is all the cost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wamrt.arm import kinematics
from wamrt.arm.frames import robot_to_base
from wamrt.arm.models import Model, dof
from wamrt.arm.params import (
    CONTROL_SIGNAL_LIMIT,
    DAMPING,  # the arm model's viscous friction [N·m·s/rad] (MuJoCo damping of the emulated plant)
    FRICTION,  # ... and its Coulomb friction [N·m] (MuJoCo frictionloss)
    JOINT_LOWER,
    JOINT_UPPER,
    KD,
    KP,
    TORQUE_LIMIT,
    VELOCITY_FILTER_OMEGA,  # libbarrett joint_velocity_filter low-pass [rad/s] (§2.7)
    arm_params,
)
from wamrt.task import TABLE_WORKSPACE, Workspace, clamp_to_workspace

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ATTRACTOR_KP = 25.0  # eq. 1 stiffness [s⁻²]: ω = 5 rad/s
ATTRACTOR_VMAX = 1.0  # joint-reference speed limit [rad/s] (IRI MoveIt's 1.0 rad/s, §2.4)
# Joint-reference acceleration limit [rad/s²]. Eq. 1 alone starts a 1.5 rad move with Kp·Δq ≈ 37 rad/s²:
# from home that throws J2 against its 40 N·m limit and J4 into its stop, and the wrist rings (seen on the
# emulated arm in real time). 2 rad/s² still follows a hand moving the tool at 0.25 m/s within ~0.2 s.
ATTRACTOR_AMAX = 2.0
LIMIT_MARGIN = math.radians(5.0)  # soft joint limits: the hard ones minus 5° (§2.3, §7)
MOVE_VMAX = 0.5  # libbarrett moveTo joint-space defaults [rad/s], [rad/s²] (§2.4)
MOVE_AMAX = 0.5


def _frozen(values: ArrayLike) -> Array:
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


# ---------------------------------------------------------------------------------------------- gains


# The compliant terms' constants (docs/wam-model.md §9, control law: feed-forward terms). The defaults
# below are what Gains takes when nothing else is given; the bounds are what it accepts (a ValueError
# naming the field otherwise), so a configuration (WamOptions) cannot set an unsafe law either.
FRICTION_V_EPS = 0.02  # [rad/s] smooth sign of the friction feed-forward, tanh(q̇_ref / v_eps): ≥ 96 % of the
# Coulomb term at 0.04 rad/s, far below the task line's joint speeds (0.1-0.3 rad/s); it fades over the last
# few mrad of a stop instead of flipping, and it is exactly 0 with the reference at rest.
V_EPS_MIN, V_EPS_MAX = 1e-3, 0.5  # [rad/s]: a sharper sign chatters with the reference's rounding, a softer
# one leaves most of the Coulomb term out at the task's speeds
FRICTION_SCALE_MAX = 2.0  # beyond twice the model's friction the feed-forward would push the arm, not free it
KI_RATE = 2.0  # [1/s] default ki = KI_RATE·kp per joint: the integral's zero at 2 rad/s, far below every PD
# corner (kp/kd ≥ 90 rad/s), removes a steady error with a time constant of about 0.5 s. libbarrett ships
# ki = (2.5, 5, 2, 0.5, 0.5, 0.5, 0.1), about 1e-3·kp: minutes to act, nothing within a 10 s task (§2.7).
KI_RATE_MAX = 3.0  # [1/s] ki above KI_RATE_MAX·kp is refused. A PID on inertia I is stable only while
# ki/kp < kd/I (Routh); the worst case is J1 with the arm stretched out horizontally, I ≈ 2.8 kg·m² with its
# armature: kd/I ≈ 3.6/s. The default keeps a margin of 1.8 there, 2.5 or more on the task line.
INTEGRAL_LIMIT = 0.1 * TORQUE_LIMIT  # [N·m] the integral's clamp: (2.5, 4, 1.5, 1.5, 0.5, 0.5, 0.5), 8-10x
# the model's Coulomb friction, enough for it and a modest model error (an unmodelled 0.3 kg at the tool is
# ≈ 1.5 N·m at J2), and at most that torque step when the integral is dropped (hold, re-activation)
INTEGRAL_LIMIT_MAX_FRACTION = 0.25  # a clamp above a quarter of the joint's torque limit is refused
INTEGRAL_DT_MAX = 0.01  # [s] a late cycle integrates at most this long (the loop's dt after a stall)


def _empty() -> Array:
    return np.zeros(0)  # a per-joint field's "not given": Gains puts its default for n joints there


@dataclass(frozen=True)
class Gains:
    """Every gain and constant of the joint torque law (:func:`joint_torques`), in one record.

    libbarrett's joint PD gains and the PD output clamp (joint_position_control, docs/wam-model.md §2.5,
    §2.7), and the compliant terms on top of them (docs/wam-model.md §9):
    the friction feed-forward ``friction_scale·(friction·tanh(q̇_ref/v_eps) + viscous·q̇_ref)`` from the arm
    model's Coulomb and viscous friction, and the integral of ``ki·(q_ref − q)``, clamped to
    ``±integral_limit``. ``friction_on`` / ``integral_on`` switch each term off (the plain gravity + PD law
    when both are off). A per-joint field left empty takes its default for n joints (:data:`KI_RATE`·kp,
    :data:`INTEGRAL_LIMIT`, wam7w's ``FRICTION`` and ``DAMPING``, a scale of 1; :meth:`for_model` takes the
    model's own friction); a single number is one for every joint. A value out of bounds is a ValueError
    naming the field and the joint.
    """

    kp: Array = field(default_factory=lambda: _frozen(KP))  # [N·m/rad]
    kd: Array = field(default_factory=lambda: _frozen(KD))  # [N·m·s/rad]
    limit: Array = field(default_factory=lambda: _frozen(CONTROL_SIGNAL_LIMIT))  # control_signal_limit [N·m]
    ki: Array = field(default_factory=_empty)  # [N·m/(rad·s)]; empty: KI_RATE·kp
    integral_limit: Array = field(
        default_factory=_empty
    )  # [N·m] the integral torque's clamp; empty: INTEGRAL_LIMIT[:n]
    friction: Array = field(default_factory=_empty)  # the model's Coulomb friction [N·m]; empty: wam7w's FRICTION[:n]
    viscous: Array = field(default_factory=_empty)  # ... and its viscous friction [N·m·s/rad]; empty: DAMPING[:n]
    friction_scale: Array = field(
        default_factory=_empty
    )  # per joint, both parts (1 = the model's numbers); empty: all 1
    v_eps: float = FRICTION_V_EPS  # [rad/s]
    friction_on: bool = True
    integral_on: bool = True
    # what the law uses, derived: the feed-forward's coefficients and ki, zero where a term is off
    coulomb_ff: Array = field(init=False, repr=False, compare=False)
    viscous_ff: Array = field(init=False, repr=False, compare=False)
    ki_used: Array = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("kp", "kd", "limit"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        if not self.kp.shape == self.kd.shape == self.limit.shape or self.kp.ndim != 1:
            raise ValueError("kp, kd and limit must be 1-D arrays of one length")
        n = len(self.kp)
        if n > len(TORQUE_LIMIT):
            raise ValueError(f"gains for {n} joints: the WAM has at most {len(TORQUE_LIMIT)}")
        defaults = {
            "ki": KI_RATE * self.kp,
            "integral_limit": INTEGRAL_LIMIT[:n],
            "friction": FRICTION[:n],
            "viscous": DAMPING[:n],
            "friction_scale": np.ones(n),
        }
        for name, default in defaults.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.size == 0:
                value = default
            elif value.ndim == 0:
                value = np.full(n, float(value))  # one number for every joint
            object.__setattr__(self, name, _frozen(value))
            if value.shape != (n,):
                raise ValueError(f"{name} must have {n} entries (one per joint), got {value.tolist()}")
        object.__setattr__(self, "v_eps", float(self.v_eps))
        problems = _gain_problems(self)
        if problems:
            raise ValueError("; ".join(problems))
        scale = self.friction_scale
        zero = np.zeros(n)
        object.__setattr__(self, "coulomb_ff", _frozen(scale * self.friction if self.friction_on else zero))
        object.__setattr__(self, "viscous_ff", _frozen(scale * self.viscous if self.friction_on else zero))
        object.__setattr__(self, "ki_used", _frozen(self.ki if self.integral_on else zero))

    @property
    def n(self) -> int:
        return len(self.kp)

    @classmethod
    def for_model(cls, model: Model = "wam7w", **terms: Any) -> Gains:
        """wam7w's gains for the first ``dof(model)`` joints (J1-J4 for wam4), the friction feed-forward
        from *model*'s own friction; *terms*: any other field (``ki=…``, ``friction_on=False``, …)."""
        n = dof(model)
        arm = arm_params(model)
        base: dict[str, Any] = {
            "kp": arm.kp[:n],
            "kd": arm.kd[:n],
            "limit": arm.control_signal_limit[:n],
            "friction": arm.friction[:n],
            "viscous": arm.damping[:n],
        }
        return cls(**(base | terms))

    def plain(self) -> Gains:
        """These gains without the compliant terms: gravity + PD alone (today's law, the benchmark's baseline)."""
        return replace(self, friction_on=False, integral_on=False)

    def law_floats(self, torque_limit: ArrayLike | None = None) -> LawFloats:
        """The per-joint numbers of :func:`joint_torques_floats` as lists of floats (*torque_limit*: default
        ``TORQUE_LIMIT[:n]``)."""
        tl = TORQUE_LIMIT[: self.n] if torque_limit is None else np.broadcast_to(torque_limit, (self.n,))
        columns = {
            "kp": self.kp.tolist(),
            "kd": self.kd.tolist(),
            "pd_limit": self.limit.tolist(),
            "torque_limit": np.asarray(tl, dtype=float).tolist(),
            "coulomb": self.coulomb_ff.tolist(),
            "viscous": self.viscous_ff.tolist(),
            "ki": self.ki_used.tolist(),
            "integral_limit": self.integral_limit.tolist(),
        }
        return LawFloats(**columns, v_eps=self.v_eps, joints=tuple(zip(*columns.values(), strict=True)))


def _gain_problems(g: Gains) -> list[str]:
    """What is wrong with *g*'s compliant terms, each naming the field, joint and bound."""
    problems = []
    n = g.n

    def check(name: str, values: Array, hi: Array | float, unit: str, bound: str, why: str) -> None:
        top = np.broadcast_to(hi, (n,))
        bad = [
            f"J{j + 1} = {float(values[j]):g}{unit}"
            for j in range(n)
            if not (math.isfinite(float(values[j])) and 0.0 <= float(values[j]) <= top[j])
        ]
        if bad:
            most = ", ".join(f"{x:g}" for x in top)
            problems.append(f"{name} out of bounds at {', '.join(bad)}: each in [0, {bound}], at most ({most}): {why}")

    check(
        "ki",
        g.ki,
        KI_RATE_MAX * g.kp,
        " N·m/(rad·s)",
        f"{KI_RATE_MAX:g}/s × kp",
        "a faster integral rings the joint",
    )
    check(
        "integral_limit",
        g.integral_limit,
        INTEGRAL_LIMIT_MAX_FRACTION * TORQUE_LIMIT[:n],
        " N·m",
        f"{INTEGRAL_LIMIT_MAX_FRACTION:g} × the torque limit",
        "the clamp must stay well below the torque limits",
    )
    check("friction", g.friction, 0.1 * TORQUE_LIMIT[:n], " N·m", "0.1 × the torque limit", "Coulomb friction")
    check("viscous", g.viscous, g.kd, " N·m·s/rad", "kd", "viscous friction")
    check(
        "friction_scale",
        g.friction_scale,
        FRICTION_SCALE_MAX,
        "",
        f"{FRICTION_SCALE_MAX:g}",
        "1 is the model's friction; more than twice it would push the arm",
    )
    if not (math.isfinite(g.v_eps) and V_EPS_MIN <= g.v_eps <= V_EPS_MAX):
        problems.append(
            f"v_eps = {g.v_eps:g} rad/s: must lie in [{V_EPS_MIN:g}, {V_EPS_MAX:g}] (the friction feed-forward's "
            "smooth sign: sharper chatters, softer leaves the Coulomb term out)"
        )
    return problems


@dataclass(frozen=True, slots=True)
class LawFloats:
    """:class:`Gains` as lists of floats per joint, for :func:`joint_torques_floats` (the 2 ms loop)."""

    kp: list[float]
    kd: list[float]
    pd_limit: list[float]
    torque_limit: list[float]
    coulomb: list[float]  # friction feed-forward: Coulomb part (0 where off) [N·m]
    viscous: list[float]  # ... viscous part [N·m·s/rad]
    v_eps: float
    ki: list[float]  # 0 where the integral is off
    integral_limit: list[float]
    # the same per joint, (kp, kd, pd_limit, torque_limit, coulomb, viscous, ki, integral_limit): one tuple
    # unpacked per joint is cheaper in the loop than eight lists indexed
    joints: tuple[tuple[float, ...], ...]


# ------------------------------------------------------------------------------------ velocity filter


def filter_velocity(
    prev_q: ArrayLike, q: ArrayLike, prev_v: ArrayLike, dt: float, omega: float = VELOCITY_FILTER_OMEGA
) -> Array:
    """Low-passed finite-difference joint velocity (libbarrett joint_velocity_filter, docs/wam-model.md §2.7).

    First-order low-pass ``ω/(s + ω)`` of ``(q − prev_q)/dt``, discretised exactly for an input held over
    the step: ``v = a·prev_v + (1 − a)·(q − prev_q)/dt``, ``a = exp(−ω·dt)`` ∈ [0, 1), stable for any
    ``dt > 0``.
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    a = math.exp(-omega * dt)
    diff = (np.asarray(q, dtype=float) - np.asarray(prev_q, dtype=float)) / dt
    return a * np.asarray(prev_v, dtype=float) + (1.0 - a) * diff


@dataclass(frozen=True)
class VelocityFilter:
    """State of :func:`filter_velocity`: the last joint angles and filtered velocity."""

    q: Array
    v: Array
    omega: float = VELOCITY_FILTER_OMEGA

    @classmethod
    def start(cls, q: ArrayLike, omega: float = VELOCITY_FILTER_OMEGA) -> VelocityFilter:
        """A filter at rest at *q*."""
        q = np.array(q, dtype=float)
        return cls(q=q, v=np.zeros_like(q), omega=omega)

    def update(self, q: ArrayLike, dt: float) -> VelocityFilter:
        """The filter after the new measurement *q*, *dt* seconds after the last one."""
        return VelocityFilter(np.array(q, dtype=float), filter_velocity(self.q, q, self.v, dt, self.omega), self.omega)


# ----------------------------------------------------------------------------------------- attractor


def soft_limits(model: Model = "wam7w", margin: float = LIMIT_MARGIN) -> tuple[Array, Array]:
    """Joint limits of *model* shrunk by *margin* [rad] on each side (docs/wam-model.md §2.3)."""
    n = dof(model)
    return JOINT_LOWER[:n] + margin, JOINT_UPPER[:n] - margin


def attractor_step(
    p: ArrayLike,
    pd: ArrayLike,
    goal: ArrayLike,
    dt: float,
    kp: ArrayLike = ATTRACTOR_KP,
    kd: ArrayLike | None = None,
    *,
    vmax: ArrayLike = ATTRACTOR_VMAX,
    amax: ArrayLike | None = ATTRACTOR_AMAX,
    limits: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[Array, Array]:
    """One semi-implicit Euler step of the joint reference's attractor ``p̈ = Kp·(g − p) − Kd·ṗ`` (eq. 1).

    ``ṗ ← ṗ + dt·p̈``, clipped to ±*vmax* per joint, then ``p ← p + dt·ṗ``: p moves at most ``vmax·dt``
    per step, so a jump of the goal never makes the reference jump. With *amax*, p̈ is clipped to ±amax
    and ṗ to ``√(2·amax·|g − p|)`` too, the speed from which the reference can still stop at the goal, and
    to ``|g − p|/dt``, so a step never passes the goal. ``kd=None`` is critical damping of
    the discrete system, ``Kd = 2·√Kp − dt·Kp`` (a double pole at ``1 − dt·√Kp``; → 2·√Kp as dt → 0),
    so a step from rest never overshoots (needs ``dt·√Kp < 1``). p is clipped to *limits* (default
    :func:`soft_limits` for n = 7 or 4 joints) and ṗ zeroed where clipped; a joint already outside them
    may only move back in (the range is widened to hold the current p: no jump either).
    Returns the new ``(p, ṗ)``.
    """
    p, pd, goal = (np.asarray(v, dtype=float) for v in (p, pd, goal))
    kp = np.asarray(kp, dtype=float)
    kd = 2.0 * np.sqrt(kp) - dt * kp if kd is None else np.asarray(kd, dtype=float)
    v_max = np.asarray(vmax, dtype=float)
    if limits is None:
        limits = soft_limits("wam4" if p.shape[-1] == 4 else "wam7w")
    lo = np.minimum(np.asarray(limits[0], dtype=float), p)
    hi = np.maximum(np.asarray(limits[1], dtype=float), p)
    acc = kp * (goal - p) - kd * pd  # eq. 1
    if amax is not None:
        a_max = np.asarray(amax, dtype=float)
        acc = np.clip(acc, -a_max, a_max)
        e = np.abs(goal - p)
        h = 0.5 * a_max * dt  # braking distance of discrete steps from speed v: v²/(2·amax) + v·dt/2
        v_max = np.minimum(v_max, np.minimum(np.sqrt(h * h + 2.0 * a_max * e) - h, e / dt))
    pd_new = np.clip(pd + dt * acc, -v_max, v_max)
    p_free = p + dt * pd_new
    p_new = np.clip(p_free, lo, hi)
    return p_new, np.where(p_new != p_free, 0.0, pd_new)


def attractor_step_floats(
    p: Sequence[float],
    pd: Sequence[float],
    goal: Sequence[float],
    dt: float,
    kp: float,
    vmax: float,
    amax: float | None,
    lower: Sequence[float],
    upper: Sequence[float],
) -> tuple[list[float], list[float]]:
    """:func:`attractor_step` of one pose in Python floats (eq. 1): scalar *kp*, *vmax*, *amax*, critical
    damping ``Kd = 2·√Kp − dt·Kp``, soft limits *lower*/*upper* per joint. Returns the new ``(p, ṗ)``.

    Every sequence has n entries (not checked: this runs every 2 ms; a short one raises IndexError).
    Indexed loops over preallocated lists: about a fifth cheaper than ``zip`` and ``append`` here."""
    n = len(p)
    kd = 2.0 * math.sqrt(kp) - dt * kp
    sqrt = math.sqrt
    h = 0.0 if amax is None else 0.5 * amax * dt  # braking distance term, as in attractor_step
    p_new = [0.0] * n
    pd_new = [0.0] * n
    for i in range(n):
        pi, vi = p[i], pd[i]
        e = goal[i] - pi
        acc = kp * e - kd * vi  # eq. 1
        vlim = vmax
        if amax is not None:
            if acc < -amax:
                acc = -amax
            elif acc > amax:
                acc = amax
            ae = e if e >= 0.0 else -e  # |e| without a call
            brake = sqrt(h * h + 2.0 * amax * ae) - h  # from this speed it can still stop at the goal
            land = ae / dt  # ... and this one does not pass the goal in one step
            cap = brake if brake < land else land
            if cap < vlim:
                vlim = cap
        v = vi + dt * acc
        if v < -vlim:
            v = -vlim
        elif v > vlim:
            v = vlim
        free = pi + dt * v
        lo, hi = lower[i], upper[i]
        if pi < lo:  # a joint outside the limits may only move back in
            lo = pi
        if pi > hi:
            hi = pi
        if free < lo:  # clipped: stopped at the limit (ṗ stays 0)
            p_new[i] = lo
        elif free > hi:
            p_new[i] = hi
        else:
            p_new[i], pd_new[i] = free, v
    return p_new, pd_new


def max_abs_difference(a: Sequence[float], b: Sequence[float]) -> float:
    """``max |a_i − b_i|`` of two equal-length float sequences (0 for empty ones)."""
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        d = x - y if x > y else y - x
        if d > worst:
            worst = d
    return worst


# ------------------------------------------------------------------------------------------- torques


def friction_feedforward(qd_ref: ArrayLike, gains: Gains) -> Array:
    """The friction feed-forward [N·m] of the reference velocity: ``fc·tanh(q̇_ref/v_eps) + fv·q̇_ref``,
    fc and fv the model's Coulomb and viscous friction times ``friction_scale`` (0 with ``friction_on``
    off). The reference's velocity, not the measured one: it is smooth, so the term never chatters with
    encoder noise, and it is exactly 0 while the reference is at rest."""
    v = np.asarray(qd_ref, dtype=float)
    return gains.coulomb_ff * np.tanh(v / gains.v_eps) + gains.viscous_ff * v


def joint_torques(
    q: ArrayLike,
    qd: ArrayLike,
    q_ref: ArrayLike,
    qd_ref: ArrayLike,
    gains: Gains,
    gravity: ArrayLike,
    *,
    torque_limit: ArrayLike | None = None,
    integral: ArrayLike | None = None,
) -> tuple[Array, BoolArray]:
    """Joint torques [N·m]: gravity + PD + friction feed-forward + integral, docs/design.md §5,
    docs/wam-model.md §2.5, §7, §9.

    ``τ = gravity + clamp(Kp·(q_ref − q) + Kd·(q̇_ref − q̇), ±gains.limit) + τ_f(q̇_ref) + I``, τ_f from
    :func:`friction_feedforward`, I the *integral* torque so far (default 0; the state :func:`integral_step`
    advances). Only the PD part is clamped to ``gains.limit`` (J2's gravity, ≈ 26 N·m on the task lines,
    exceeds its 20 N·m PD clamp and must pass); the total is then clamped to *torque_limit* (default
    ``wam_params.TORQUE_LIMIT``) as a last safety net, whatever the other terms add. Returns ``(tau,
    saturated)``, saturated True per joint where either clamp acted.
    """
    q, qd, q_ref, qd_ref, gravity = (np.asarray(v, dtype=float) for v in (q, qd, q_ref, qd_ref, gravity))
    pd = gains.kp * (q_ref - q) + gains.kd * (qd_ref - qd)
    pd_c = np.clip(pd, -gains.limit, gains.limit)
    tl = TORQUE_LIMIT[: gains.n] if torque_limit is None else np.asarray(torque_limit, dtype=float)
    tau = gravity + pd_c + friction_feedforward(qd_ref, gains)
    if integral is not None:
        tau = tau + np.asarray(integral, dtype=float)
    tau_c = np.clip(tau, -tl, tl)
    return tau_c, np.asarray((pd_c != pd) | (tau_c != tau))


def integral_dt(dt: float) -> float:
    """The time a cycle of *dt* s integrates: dt up to :data:`INTEGRAL_DT_MAX`, 0 unless dt > 0 (NaN too)."""
    if not dt > 0.0:
        return 0.0
    return dt if dt < INTEGRAL_DT_MAX else INTEGRAL_DT_MAX


def integral_step(
    integral: ArrayLike, q_ref: ArrayLike, q: ArrayLike, saturated: ArrayLike, gains: Gains, dt: float
) -> Array:
    """The integral torque [N·m] after a cycle: ``I + ki·(q_ref − q)·dt`` clamped to ``±integral_limit``,
    with anti-windup by conditional integration: where the cycle's torque was *saturated* (either clamp of
    :func:`joint_torques`) I is kept as it was (within the clamp, should that have shrunk since). dt counts
    up to :data:`INTEGRAL_DT_MAX` (a late cycle does not integrate its whole stall, :func:`integral_dt`),
    and a step that is not a number (a bad sample) is not taken."""
    lim = gains.integral_limit
    integral = np.asarray(integral, dtype=float)
    kept = np.clip(integral, -lim, lim)
    e = np.asarray(q_ref, dtype=float) - np.asarray(q, dtype=float)
    stepped = integral + gains.ki_used * e * integral_dt(dt)
    stepped = np.where(np.isnan(stepped), kept, np.clip(stepped, -lim, lim))
    return np.where(np.asarray(saturated, dtype=bool), kept, stepped)


def joint_torques_floats(
    q: Sequence[float],
    qd: Sequence[float],
    q_ref: Sequence[float],
    qd_ref: Sequence[float],
    gravity: Sequence[float],
    law: LawFloats,
    integral: Sequence[float],
    dt: float,
) -> tuple[list[float], list[bool], list[float]]:
    """:func:`joint_torques` then :func:`integral_step`, of one pose in Python floats: gravity + PD (the PD
    clamped to ``law.pd_limit``) + friction feed-forward + *integral*, the total clamped to
    ``law.torque_limit``; then the integral advanced where the torque was not saturated. Returns ``(tau,
    saturated, new integral)``. Every sequence has n = ``len(q)`` entries (not checked, as in
    :func:`attractor_step_floats`)."""
    n = len(q)
    tau_out = [0.0] * n
    saturated = [False] * n
    integral_out = [0.0] * n
    joints, v_eps, tanh = law.joints, law.v_eps, math.tanh
    dt_i = integral_dt(dt)
    for i in range(n):
        kp, kd, lim, tl, fc, fv, ki, il = joints[i]
        e = q_ref[i] - q[i]
        v = qd_ref[i]
        pd = kp * e + kd * (v - qd[i])
        acc = integral[i]
        if -lim <= pd <= lim:  # the usual case first: neither clamp acts, the integral steps
            tau = gravity[i] + pd + (fc * tanh(v / v_eps) + fv * v) + acc
            if -tl <= tau <= tl:
                tau_out[i] = tau
                x = acc + ki * e * dt_i
                if -il <= x <= il:
                    integral_out[i] = x
                else:  # clamped (x is a number here: e, and so pd, would not be otherwise)
                    integral_out[i] = il if x > il else -il
                continue
        else:
            if pd > lim:
                pd = lim
            elif pd < -lim:
                pd = -lim  # (NaN stays NaN, as in np.clip: the flag says saturated, the integral is kept)
            tau = gravity[i] + pd + (fc * tanh(v / v_eps) + fv * v) + acc
        # saturated (either clamp): the total clamped, the integral kept as it was (anti-windup; within the
        # clamp, should the gains have changed since)
        saturated[i] = True
        tau_out[i] = tl if tau > tl else (-tl if tau < -tl else tau)
        integral_out[i] = il if acc > il else (-il if acc < -il else acc)
    return tau_out, saturated, integral_out


# ------------------------------------------------------------------------------ Cartesian speed limit


def elbow_speed(points0: Sequence[float], points1: Sequence[float], dt: float) -> float:
    """Speed [m/s] of the faster of the elbow and the point beyond it between two poses *dt* s apart; each
    pose's points as six floats ``(elbow x, y, z, beyond x, y, z)`` (:func:`kinematics.elbow_points`)."""
    ex0, ey0, ez0, bx0, by0, bz0 = points0
    ex1, ey1, ez1, bx1, by1, bz1 = points1
    elbow = math.hypot(ex1 - ex0, ey1 - ey0, ez1 - ez0)
    beyond = math.hypot(bx1 - bx0, by1 - by0, bz1 - bz0)
    return (elbow if elbow > beyond else beyond) / dt


def elbow_levers(dh: Sequence[Sequence[float]], beyond: float) -> list[float]:
    """Upper bounds [m], over every pose, of the distance of the elbow and of the point *beyond* it from the
    axes of J1..J4, from the first four DH rows ``(a, α, d)``: axis i passes through frame i−1's origin, and
    the links from there out are ``√(a² + d²)`` long each, plus *beyond* for the second point."""
    links = [math.hypot(row[0], row[2]) for row in dh[:4]]
    return [sum(links[i:3]) + links[3] + beyond for i in range(4)]


def tool_levers(dh: Sequence[Sequence[float]], tool_offset: float) -> list[float]:
    """Upper bounds [m], over every pose, of the tool plate's distance from the axis of each joint, from the
    DH rows ``(a, α, d)`` (as :func:`elbow_levers`, out to the last frame and *tool_offset* beyond it): the
    tool moves at most ``Σ |Δq_i|·r_i`` along a straight joint step."""
    links = [math.hypot(row[0], row[2]) for row in dh]
    return [sum(links[i:]) + abs(tool_offset) for i in range(len(links))]


def elbow_step_bound(prev: Sequence[float], ref: Sequence[float], levers: Sequence[float]) -> float:
    """An upper bound [m] of how far the elbow points move from *prev* to *ref*: ``Σ |Δq_i|·r_i``, J1..J4.

    Along the straight joint path each point moves at ``|Σ (z_i × (p − o_i))·q̇_i| ≤ Σ |q̇_i|·r_i``, so the
    distance between its ends is at most that: below ``cartesian_vmax·dt`` the exact check cannot cap."""
    bound = 0.0
    for i in range(4):
        d = ref[i] - prev[i]
        bound += (d if d >= 0.0 else -d) * levers[i]
    return bound


def scale_step(
    prev: Sequence[float], ref: Sequence[float], ref_d: Sequence[float], s: float
) -> tuple[list[float], list[float]]:
    """A reference step shrunk by *s* ∈ (0, 1]: ``(prev + s·(ref − prev), s·ref_d)``."""
    return [p + s * (r - p) for p, r in zip(prev, ref, strict=True)], [s * v for v in ref_d]


# ----------------------------------------------------------------------------------------- workspace


def goal_from_point(
    point: ArrayLike,
    model: Model,
    q_current: ArrayLike,
    goal: ArrayLike | None = None,
    *,
    workspace: Workspace = TABLE_WORKSPACE,
    yaw: ArrayLike | None = None,
) -> tuple[Array, BoolArray]:
    """Attractor goal g of eq. 1 for a directional point in the robot frame (docs/design.md §4-5, docs/wam-model.md §6).

    Clamp to *workspace*, convert to the base frame, solve tool-down IK (:func:`kinematics.ik`, the DLS
    fallback seeded with *q_current*), tool yaw q7 = *yaw* (default: q_current's q7, so the wrist does not
    roll). Where IK fails (or the point is not finite) the current *goal* (default *q_current*) is kept and
    ok is False. Batched over ``(..., 3)`` points; 7-DOF models only (ValueError for wam4).
    """
    if dof(model) != 7:
        raise ValueError(f"tool-down goals need a 7-DOF wrist, not {model!r}")
    q_current = np.asarray(q_current, dtype=float)
    keep = q_current if goal is None else np.asarray(goal, dtype=float)
    p = np.asarray(point, dtype=float)
    finite = np.all(np.isfinite(p), axis=-1)
    clamped, _ = clamp_to_workspace(np.where(finite[..., None], p, workspace.lower), workspace)
    yaw = q_current[..., 6] if yaw is None else yaw
    q, ok = kinematics.ik(robot_to_base(clamped), model, seed=q_current, yaw=yaw)
    ok = np.asarray(ok & finite)
    return np.where(ok[..., None], q, keep), ok


# -------------------------------------------------------------------------------------- move profile


@dataclass(frozen=True)
class Profile:
    """Synchronised trapezoidal joint move ``q(t) = q0 + s(t)·(q1 − q0)``, s: 0 → 1 (libbarrett moveTo)."""

    q0: Array
    q1: Array
    accel: float  # s̈ during the ramps [1/s²]
    t_acc: float  # duration of each ramp [s]
    t_flat: float  # duration of the constant-speed phase [s] (0: triangular profile)

    @property
    def duration(self) -> float:
        return 2.0 * self.t_acc + self.t_flat

    @property
    def peak_rate(self) -> float:
        """Peak ṡ [1/s]; joint i peaks at ``|q1 − q0|_i · peak_rate``."""
        return self.accel * self.t_acc


def trapezoid(q0: ArrayLike, q1: ArrayLike, vmax: ArrayLike = MOVE_VMAX, amax: ArrayLike = MOVE_AMAX) -> Profile:
    """The fastest straight joint-space move q0 → q1 with |q̇_i| ≤ vmax_i, |q̈_i| ≤ amax_i (docs/wam-model.md §2.4).

    All joints share one trapezoidal (triangular for short moves) time law s(t), so they start and
    arrive together; the joint that needs the longest sets it. vmax, amax: scalars or per joint.
    """
    q0, q1 = np.array(q0, dtype=float), np.array(q1, dtype=float)
    dist = np.abs(q1 - q0)
    vmax, amax = np.broadcast_to(vmax, dist.shape), np.broadcast_to(amax, dist.shape)
    if np.any(vmax <= 0) or np.any(amax <= 0):
        raise ValueError("vmax and amax must be > 0")
    moving = dist > 0
    if not moving.any():
        return Profile(q0, q1, accel=0.0, t_acc=0.0, t_flat=0.0)
    v = float(np.min(vmax[moving] / dist[moving]))  # ṡ limit
    a = float(np.min(amax[moving] / dist[moving]))  # s̈ limit
    if v * v >= a:  # triangular: the peak ṡ = √a stays below v
        return Profile(q0, q1, accel=a, t_acc=math.sqrt(1.0 / a), t_flat=0.0)
    return Profile(q0, q1, accel=a, t_acc=v / a, t_flat=1.0 / v - v / a)


def sample(profile: Profile, t: ArrayLike) -> tuple[Array, Array]:
    """``(q, q̇)`` of *profile* at time(s) *t* ``(...)`` → ``(..., n)`` each; q0 before 0, q1 after the end."""
    t = np.asarray(t, dtype=float)
    a, ta, total, vp = profile.accel, profile.t_acc, profile.duration, profile.peak_rate
    tc = np.clip(t, 0.0, total)
    rest = total - tc
    s = np.where(
        tc < ta, 0.5 * a * tc**2, np.where(tc <= total - ta, 0.5 * a * ta**2 + vp * (tc - ta), 1.0 - 0.5 * a * rest**2)
    )
    sd = np.where(tc < ta, a * tc, np.where(tc <= total - ta, vp, a * rest))
    sd = np.where((t <= 0.0) | (t >= total), 0.0, sd)
    dq = profile.q1 - profile.q0
    q = np.where((t >= total)[..., None], profile.q1, profile.q0 + s[..., None] * dq)  # q1 exactly at the end
    return q, sd[..., None] * dq


def sample_floats(profile: Profile, t: float) -> tuple[list[float], list[float]]:
    """:func:`sample` at one time *t*, in Python floats: ``(q, q̇)`` as lists of n."""
    a, ta, total, vp = profile.accel, profile.t_acc, profile.duration, profile.peak_rate
    tc = 0.0 if t < 0.0 else (total if t > total else t)
    rest = total - tc
    if tc < ta:
        s, sd = 0.5 * a * tc**2, a * tc
    elif tc <= total - ta:
        s, sd = 0.5 * a * ta**2 + vp * (tc - ta), vp
    else:
        s, sd = 1.0 - 0.5 * a * rest**2, a * rest
    if t <= 0.0 or t >= total:
        sd = 0.0
    q0, q1 = profile.q0.tolist(), profile.q1.tolist()
    dq = [b - c for b, c in zip(q1, q0, strict=True)]
    q = q1 if t >= total else [c + s * d for c, d in zip(q0, dq, strict=True)]  # q1 exactly at the end
    return q, [sd * d for d in dq]


# ------------------------------------------------------------------------------------------ staleness


def target_fresh(last_stamp: float | None, now: float, timeout: float) -> bool:
    """True while the latest directional point (received at *last_stamp*, same clock as *now*) is usable.

    Stale when there is none, when it is older than *timeout* [s], or when it is more than *timeout* in
    the future (a clock mix-up); NaN stamps are stale. A stale target makes the driver hold its goal.
    """
    return last_stamp is not None and abs(now - last_stamp) <= timeout
