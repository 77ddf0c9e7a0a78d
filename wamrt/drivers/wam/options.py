"""Options of the ``wam`` node (light: read by config checks without the driver).

:class:`StartupOptions` are the start-up parameters the configuration sets; the start-up sequence
(:class:`~wamrt.drivers.wam.startup.StartupConfig`) takes them as they are, and :class:`WamOptions` is
them plus the node's own, among them the control law's compliant terms: :meth:`WamOptions.gains` makes
the controller's :class:`~wamrt.drivers.wam.control.Gains` of them, where their defaults and bounds live.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import msgspec
from msgspec import Meta

from wamrt.arm.models import Model
from wamrt.arm.params import CARTESIAN_VMAX, DEFAULT_IPNM, SAFETY_TL2, SAFETY_VL2_MPS
from wamrt.drivers.wam.control import FRICTION_V_EPS, Gains

# The options' names for the Gains fields they set (an error from Gains is reported under the option's name).
GAIN_OPTIONS = {
    "ki": "ki",
    "integral_limit": "integral_limit_nm",
    "friction_scale": "friction_scale",
    "v_eps": "friction_v_eps",
    "friction_on": "friction_feedforward",
    "integral_on": "integral",
}


class StartupOptions(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """What the configuration sets of libbarrett's start-up (docs/puck-protocol.md §10)."""

    # The safety module's fault limits, written to it at start-up. A configuration may lower them below the
    # module's factory values (docs/puck-protocol.md §9.2), never raise them; VL2 must stay above the speed
    # the driver itself moves the elbow points at (CARTESIAN_VMAX), or every motion would fault.
    velocity_fault_mps: Annotated[float, Meta(gt=0)] | None = None  # VL2 (VL1 = 0.9·VL2); None: the module's
    torque_fault_nm: Annotated[float, Meta(gt=0)] | None = None  # TL2 (TL1 = 0.9·TL2) at the motor, IPNM 2700
    wake_settle_s: Annotated[float, Meta(ge=0, le=60)] = 1.0  # after the last wake
    idle_timeout_s: Annotated[float, Meta(gt=0, le=86400)] = 300.0  # how long to wait for the operator's Shift-idle

    def __post_init__(self) -> None:
        problems = []
        v, t = self.velocity_fault_mps, self.torque_fault_nm
        if v is not None and not (CARTESIAN_VMAX < v <= SAFETY_VL2_MPS):
            problems.append(
                f"velocity_fault_mps = {v:g}: the safety module's VL2 must lie in ({CARTESIAN_VMAX:g}, "
                f"{SAFETY_VL2_MPS:g}] m/s (its factory limit; the driver moves the elbow at up to {CARTESIAN_VMAX:g})"
            )
        tl2 = SAFETY_TL2 / DEFAULT_IPNM
        if t is not None and not (0.0 < t <= tl2):
            problems.append(
                f"torque_fault_nm = {t:g}: the safety module's TL2 must lie in (0, {tl2:.3f}] N·m at the motor "
                f"(its factory {SAFETY_TL2} puck units at IPNM {DEFAULT_IPNM})"
            )
        if problems:
            raise ValueError("; ".join(problems))


class WamOptions(StartupOptions, kw_only=True, forbid_unknown_fields=True):
    arm: str = "arm1"  # the [[arms]] entry whose CAN bus to use (else `can` below)
    can: dict[str, Any] = {}  # CanConfig fields when the arm is not in [[arms]]
    target_timeout_s: Annotated[float, Meta(gt=0, le=5.0)] = 0.5  # no directional point this long: hold (finite)
    state_rate_hz: Annotated[float, Meta(gt=0, le=500)] = 50.0
    max_bad_cycles: Annotated[int, Meta(ge=1, le=100)] = 50  # 50 = 100 ms at 500 Hz without every reply: fault
    # No MODE reply from the safety module for this long (and three polls) while the loop runs: fault (its
    # E-stop, idle and activation could not be seen).
    safety_timeout_s: Annotated[float, Meta(ge=0.2, le=2.0)] = 0.5
    fifo_priority: Annotated[int, Meta(ge=1, le=99)] | None = None
    # mlockall(MCL_CURRENT | MCL_FUTURE) in the process hosting the loop where permitted (LimitMEMLOCK=infinity
    # or CAP_IPC_LOCK); refused, a WARNING, and ArmState.realtime / `wamrt nodes` say so.
    lock_memory: bool = True
    # The control period: libbarrett's 500 Hz (2 ms) on a real arm. Up to 4 ms (250 Hz) where a host cannot
    # keep its arms at 500 Hz (emulated arms next to the drivers on a small machine); the single-arm task
    # stays stable at 250 and 333 Hz, and the safety module's heartbeat is still fed many times over.
    period_s: Annotated[float, Meta(ge=0.002, le=0.004)] = 0.002
    # Let the loop lengthen its period (up to max_period_s) where the host cannot hold period_s with margin,
    # and refuse activation where it cannot hold even that (see wamrt/drivers/wam/timing.py).
    adaptive_period: bool = True
    max_period_s: Annotated[float, Meta(ge=0.002, le=0.004)] = 0.004
    retry_min_s: Annotated[float, Meta(gt=0, le=60)] = 0.5  # back-off between start-up tries while the arm does not
    retry_max_s: Annotated[float, Meta(gt=0, le=600)] = 5.0  # answer (not powered, link lost): doubling up to this
    # The control law's compliant terms on top of gravity + PD (docs/wam-model.md §9): each on by default,
    # each with a switch. Per-joint values are lists of 4 (wam4) or 7 entries, or one number for every joint;
    # their defaults and bounds are those of control.Gains (refused beyond them).
    friction_feedforward: bool = True  # τ_f = scale·(Coulomb·tanh(q̇_ref/v_eps) + viscous·q̇_ref), the model's
    friction_scale: float | list[float] = 1.0  # 1 = the arm model's friction (params.FRICTION, DAMPING); 0..2
    friction_v_eps: float = FRICTION_V_EPS  # [rad/s] the smooth sign's width, 0.001..0.5
    integral: bool = True  # the integral of the joint position error, with anti-windup
    ki: float | list[float] | None = None  # [N·m/(rad·s)]; None: 2/s × kp; at most 3/s × kp
    integral_limit_nm: float | list[float] | None = None  # the integral's clamp; None: 0.1 × the torque limits

    def __post_init__(self) -> None:
        super().__post_init__()
        if not math.isfinite(self.target_timeout_s):  # NaN passes the bounds' comparisons
            raise ValueError(f"target_timeout_s = {self.target_timeout_s}: must be a finite number of seconds")
        lengths = {len(v) for v in (self.friction_scale, self.ki, self.integral_limit_nm) if isinstance(v, list)}
        if not lengths <= {4, 7} or len(lengths) > 1:
            raise ValueError(
                "friction_scale, ki, integral_limit_nm: per-joint lists must all have 4 (wam4) or all 7 entries, "
                f"got lengths {sorted(lengths)}"
            )
        self.gains("wam4" if lengths == {4} else "wam7w")  # the bounds, checked where they are kept

    def gains(self, model: Model) -> Gains:
        """The controller's gains for *model* with these options' compliant terms; a ValueError naming the
        option where one is out of bounds or a per-joint list does not have the model's joints."""
        terms: dict[str, Any] = {
            "friction_scale": self.friction_scale,
            "v_eps": self.friction_v_eps,
            "friction_on": self.friction_feedforward,
            "integral_on": self.integral,
        }
        if self.ki is not None:
            terms["ki"] = self.ki
        if self.integral_limit_nm is not None:
            terms["integral_limit"] = self.integral_limit_nm
        try:
            return Gains.for_model(model, **terms)
        except ValueError as err:
            text = str(err)
            for field, option in GAIN_OPTIONS.items():
                if field != option:
                    for tail in (" out of bounds", " =", " must"):
                        text = text.replace(f"{field}{tail}", f"{option}{tail}")
            raise ValueError(f"control law ({model}): {text}") from None

    def cross_check(self, arms: list[str]) -> list[str]:
        """Problems only the whole config shows (paths relative to the node's options): the arm must be one
        of the rig's ``[[arms]]`` (when it lists any) or come with a CAN bus of its own; else the driver would
        open the default bus (the emulator's, on 127.0.0.1) for an arm the rig does not have."""
        if not arms or self.arm in arms or self.can:
            return []
        defined = ", ".join(arms)
        return [
            f"arm: {self.arm!r} is not an [[arms]] entry (defined: {defined}) and no `can` is given: "
            f'add [[arms]] name = "{self.arm}" with its can, or options.can'
        ]
