"""The arm's controller: what the control loop calls every cycle, and what commands change.

Modes: ``hold`` (keep the reference where it is), ``follow`` (the second-order attractor of eq. 1 towards
the IK of the latest directional point; a stale point means hold), ``move`` (a synchronised trapezoidal
joint profile, e.g. home). Torques are gravity compensation plus joint PD with libbarrett's gains, the PD
part clamped to control_signal_limit, plus the compliant terms (a friction feed-forward on the reference's
velocity and a clamped integral of the position error, docs/wam-model.md §9), the total clamped to the
joint torque limits (:func:`~wamrt.drivers.wam.control.joint_torques`, the gains all in ``gains``). The
integral is dropped whenever the reference is put on the arm (inactive cycles, the activation edge) and on
:meth:`hold`, so no stale integral ever pushes the arm. While the safety module is not active, the reference
tracks the measured position, so activation holds the arm where it is: at the activation edge every goal,
move and stream owner is dropped, and targets and moves are taken only while active (:meth:`offer` checks
the stream: :mod:`~wamrt.drivers.wam.targets`). Every motion obeys the same limits: the soft joint limits,
the Cartesian cap at the elbow points (a move's profile is slowed in time to keep it), and the table: a
move whose path takes the tool below the workspace's floor is refused, and no reference step of any mode
takes the tool below it (the arm stops there).

Two implementations of one control law, picked by ``dynamics=``: ``"mujoco"`` (the default) takes gravity
and the elbow points from :class:`~wamrt.arm.dynamics.ArmDynamics` and runs the per-joint arithmetic
over Python floats (``control.*_floats``), reusing the previous reference's elbow points; ``"reference"``
is the numpy code of :mod:`~wamrt.drivers.wam.control` and :mod:`~wamrt.arm.kinematics`, which the
first must match (to 1e-9, ``docs/dynamics.md``); any other :class:`~wamrt.arm.dynamics.Dynamics`
object runs the fast law on that object's gravity and elbow points.

Commands come from other threads (zenoh callbacks, the node); the loop thread calls :meth:`update`. The
dynamics object (its MjData) is the loop thread's alone: :meth:`set_point` solves IK with numpy.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from wamrt.arm import kinematics
from wamrt.arm.dynamics import ArmDynamics, Dynamics, DynamicsChoice, ReferenceDynamics
from wamrt.arm.kinematics import elbow_points, gravity_torques
from wamrt.arm.models import Model
from wamrt.arm.params import CARTESIAN_VMAX, SHOULDER_HEIGHT, TORQUE_LIMIT, arm_params
from wamrt.drivers.wam import control
from wamrt.drivers.wam.targets import TargetArbiter
from wamrt.errors import WamrtError
from wamrt.task import TABLE_WORKSPACE, Workspace, clamp_to_workspace

Mode = Literal["hold", "follow", "move"]
JointVector = np.ndarray | list[float]  # the fast law keeps its reference as lists of floats
CAP_FREE = 1.0 - 1e-9  # below this fraction of the cap, the bound on the elbow points' step skips the check
PATH_STEP = 0.01  # rad: a move's path is checked for the floor at poses this far apart (the largest joint)
SAME_START = 1e-3  # rad: a move is planned from the reference it was checked from, give or take this


class MoveRejected(WamrtError):
    """A joint move the driver will not make: not finite, the arm not active, or through the tabletop."""


@dataclass
class TargetReport:
    accepted: bool
    clamped: bool
    point: np.ndarray  # as used (robot frame), after the workspace clamp
    reason: str = ""  # why not accepted


class ArmController:
    """The arm's control law and its state. ``dynamics``: ``"mujoco"`` (the default: the fast law on an
    :class:`~wamrt.arm.dynamics.ArmDynamics` of its own, used by :meth:`update` only), ``"reference"``
    (the numpy code) or any object with the four :class:`~wamrt.arm.dynamics.Dynamics` methods (the
    fast law on its gravity and elbow points); ``fast`` says which law :meth:`update` runs."""

    def __init__(
        self,
        model: Model = "wam7w",
        *,
        gains: control.Gains | None = None,
        attractor_kp: float = control.ATTRACTOR_KP,
        joint_vmax: float = control.ATTRACTOR_VMAX,
        cartesian_vmax: float = CARTESIAN_VMAX,  # m/s at the elbow points: well below the module's VL1 (0.5), VL2 (1.0)
        target_timeout: float = 0.5,
        far_goal: float = 0.5,  # rad: a goal further than this from the reference is approached at moveTo's
        # 0.5 rad/s and 0.5 rad/s² (a big move passes the shoulder singularity at J2 = 0 on its way to the table)
        workspace: Workspace = TABLE_WORKSPACE,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,  # what the targets' stamps are compared with
        dynamics: DynamicsChoice | Dynamics = "mujoco",
    ) -> None:
        self.model = model
        self.gains = gains or control.Gains.for_model(model)
        self.attractor_kp = attractor_kp
        self.joint_vmax = joint_vmax
        self.cartesian_vmax = cartesian_vmax
        self.target_timeout = target_timeout
        self.far_goal = far_goal
        self.workspace = workspace
        self.limits = control.soft_limits(model)
        self.home = arm_params(model).home
        self._clock = clock
        self._wall = wall_clock
        self._lock = threading.Lock()
        self.mode: Mode = "hold"
        # The activation edge: the loop's first active cycle after inactive ones. Commands and targets that
        # came before it are void (the epoch counts edges both ways); the stream needs a new owner after it.
        self._active = False
        self._epoch = 0
        self.activated_at: float | None = None  # wall clock of the last activation edge
        self.arbiter = TargetArbiter(target_timeout)
        # The table: the tool plate never goes below the workspace's floor (robot frame) on any motion.
        self.floor = float(workspace.z[0])
        self.floor_stops = 0  # reference steps refused because they would take the tool below the floor
        self._floor_slack: tuple[object, float] | None = None  # (a reference, a bound below its height - floor)
        par = arm_params(model)
        self._tool_levers = control.tool_levers(par.dh.tolist(), par.tool_offset)
        self._profile_tau = 0.0  # how far into the move's profile the reference is [profile s]
        self._profile_at = 0.0  # the clock when it got there
        self._ref: JointVector | None = None
        self._ref_d: JointVector | None = None
        self._goal: np.ndarray | None = None
        self._target_stamp: float | None = None
        self._profile: control.Profile | None = None
        self._profile_t0 = 0.0
        self.stale = False
        self._saturated: np.ndarray | list[bool] = np.zeros(len(self.home), dtype=bool)
        self.last_q: np.ndarray | None = None
        self.dynamics: Dynamics
        if isinstance(dynamics, str):
            if dynamics not in ("mujoco", "reference"):
                raise ValueError(f"dynamics must be 'mujoco', 'reference' or a Dynamics object, not {dynamics!r}")
            self.dynamics = ArmDynamics(model) if dynamics == "mujoco" else ReferenceDynamics(model)
        else:
            self.dynamics = dynamics
        self.fast = not (isinstance(dynamics, str) and dynamics == "reference")  # update(): the fast law?
        self._gravity_floats: Callable[[np.ndarray], list[float]]
        self._elbow_floats: Callable[[list[float]], list[float]]
        if isinstance(self.dynamics, ArmDynamics):  # its list-returning forms save an array per call
            self._gravity_floats, self._elbow_floats = self.dynamics.gravity_floats, self.dynamics.elbow_floats
        else:
            self._gravity_floats, self._elbow_floats = self._gravity_floats_of, self._elbow_floats_of
        self._prev_points: tuple[list[float], list[float]] | None = None  # (a reference, its elbow points)
        beyond = getattr(self.dynamics, "beyond", None)  # without it, no bound: every step is checked
        self._levers = None if beyond is None else control.elbow_levers(arm_params(model).dh.tolist(), beyond)
        self._law_for: tuple[control.Gains, tuple[np.ndarray, np.ndarray]] | None = None
        self._law: tuple[control.LawFloats, list[float], list[float]] | None = None
        # The integral torque [N·m] (control.integral_step): replaced whole every cycle, zeros on every reset.
        self._integral: JointVector = [0.0] * len(self.home)

    # -- commands (any thread) -------------------------------------------------------------------
    def set_point(self, point: np.ndarray) -> TargetReport:
        """A directional point (robot frame, metres): follow the IK of it (clamped to the workspace). Taken
        only while the arm is active (:meth:`offer` also checks who sent it)."""
        with self._lock:
            epoch, active = self._epoch, self._active
        if not active:
            return TargetReport(False, False, np.asarray(point, dtype=float), "arm not active")
        return self._set_point(np.asarray(point, dtype=float), epoch)

    def offer(self, point: np.ndarray, *, source: str, seq: int, stamp: float) -> TargetReport:
        """A directional point from the target stream: :meth:`set_point` if the arbiter admits it (the arm
        active, stamped after the activation edge, from the stream's owner, in sequence; targets.py)."""
        p = np.asarray(point, dtype=float)
        why: str | None
        with self._lock:
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                self.arbiter.rejected["not finite"] += 1
                self.arbiter.last_rejection = why = f"not finite: {p.tolist()}"
            else:
                why = self.arbiter.admit(
                    source, seq, stamp, active=self._active, activated_at=self.activated_at, now=self._wall()
                )
            epoch = self._epoch
        if why is not None:
            return TargetReport(False, False, p, why)
        return self._set_point(p, epoch)

    def _set_point(self, point: np.ndarray, epoch: int) -> TargetReport:
        clamped_point, clamped = clamp_to_workspace(point, self.workspace)
        with self._lock:
            q_now = self.last_q if self.last_q is not None else self.home
            previous = self._goal
        # IK outside the lock: the loop thread takes it every cycle and must never wait for a solver.
        goal, ok = control.goal_from_point(clamped_point, self.model, q_now, previous)
        with self._lock:
            if epoch != self._epoch:  # the arm went idle (or was activated again) meanwhile: void
                return TargetReport(False, bool(clamped), clamped_point, "arm not active")
            if ok:
                self._goal = goal
                self._target_stamp = self._clock()
                if self.mode != "follow":
                    self.mode = "follow"
                    self._profile = None
        return TargetReport(bool(ok), bool(clamped), clamped_point, "" if ok else "no IK solution")

    def hold(self) -> None:
        """Stop where the reference is; the target stream loses its owner (another publisher may take it)."""
        with self._lock:
            self.mode = "hold"
            self._profile = None
            self.arbiter.release()
            self._integral = [0.0] * len(self.home)  # a hold starts without the integral of the motion before it
            if self._ref_d is not None:
                self._ref_d = np.zeros_like(self._ref_d)

    def move_to(self, q: np.ndarray, vmax: float = 0.3, amax: float = control.MOVE_AMAX) -> float:
        """A trapezoidal joint move from the current reference to *q* (clipped to the soft joint limits);
        returns its duration. :class:`MoveRejected` unless the arm is active, *q* is finite and the path keeps
        the tool above the table workspace's floor. The loop slows the move where the elbow points would
        outrun ``cartesian_vmax`` (the profile's time is stretched: same path, later arrival)."""
        n = len(self.home)
        goal = np.asarray(q, dtype=float)
        if goal.shape != (n,) or not np.all(np.isfinite(goal)):
            raise MoveRejected(f"a move needs {n} finite joint angles, got {goal.tolist()}")
        goal = np.clip(goal, *self.limits)
        for _ in range(3):  # the reference may move meanwhile (a follow): plan from the one checked
            with self._lock:
                if not self._active:
                    raise MoveRejected("the arm is not active: press Shift+Activate first")
                start = np.array(self._ref if self._ref is not None else self.last_q, dtype=float)
                epoch = self._epoch
            self._check_path(start, goal)  # kinematics outside the lock: the loop takes it every cycle
            with self._lock:
                now = np.array(self._ref, dtype=float)
                if epoch != self._epoch or not self._active:
                    raise MoveRejected("the arm is not active: press Shift+Activate first")
                if np.abs(now - start).max() > SAME_START:
                    continue
                self._profile = control.trapezoid(now, goal, vmax, amax)
                self._profile_tau, self._profile_at = 0.0, self._clock()
                self.mode = "move"
                return self._profile.duration
        raise MoveRejected("the arm does not keep still long enough to plan the move: hold first")

    def _check_path(self, start: np.ndarray, goal: np.ndarray) -> None:
        """:class:`MoveRejected` if the straight joint path takes the tool below the floor (lower than it
        starts: an arm below it may still rise)."""
        steps = max(2, int(np.ceil(np.abs(goal - start).max() / PATH_STEP)) + 1)
        path = start + np.linspace(0.0, 1.0, steps)[:, None] * (goal - start)
        z = kinematics.tool_position(path, self.model)[:, 2] + SHOULDER_HEIGHT
        allowed = min(self.floor, float(z[0]))
        if float(z.min()) < allowed - 1e-9:
            at = int(np.argmin(z))
            raise MoveRejected(
                f"the move would take the tool to {z[at]:.3f} m above the tabletop, below the workspace's "
                f"{self.floor:g} m (at {path[at].round(3).tolist()})"
            )

    # -- the loop (its thread) --------------------------------------------------------------------
    def update(self, q: np.ndarray, qd: np.ndarray, dt: float, active: bool) -> np.ndarray:
        """Joint torques [N·m] for this cycle: a new array, which the caller may keep."""
        if self.fast:
            return self._update_fast(q, qd, dt, active)
        gravity = gravity_torques(q, self.model)
        with self._lock:
            if self._follow_arm(q, active):
                return gravity
            prev = self._ref
            assert prev is not None
            step, step_d = self._next_reference(q, dt)
            kept, kept_d = self._above_floor(prev, step, step_d, self._tool_height_reference)
            ref, ref_d = np.asarray(kept, dtype=float), np.asarray(kept_d, dtype=float)  # the same arrays
            self._ref, self._ref_d = ref, ref_d
            # With the lock still held: hold() may drop the integral from another thread meanwhile.
            gains, integral = self.gains, self._integral
            tau, saturated = control.joint_torques(q, qd, ref, ref_d, gains, gravity, integral=integral)
            self._integral = control.integral_step(integral, ref, q, saturated, gains, dt)
        self.saturated = saturated
        return tau

    def _follow_arm(self, q: np.ndarray, active: bool) -> bool:
        """Both laws' first step (lock held): note the arm's pose, and put the reference on it while the arm
        is not active or has no reference yet (no windup; activation holds where the arm is). True while
        inactive: the cycle's torque is then gravity alone. Wherever the reference is put on the arm the
        integral is dropped too: the first active cycle's torque is gravity + the PD of zero error."""
        self.last_q = q
        if active != self._active:  # an edge: what was commanded before it is void; hold where the arm is
            self._active, self._epoch = active, self._epoch + 1
            self._goal, self._profile, self.mode = None, None, "hold"
            self.arbiter.release()
            if active:
                self.activated_at = self._wall()
                self._ref, self._ref_d = q.copy(), np.zeros_like(q)
                self._integral = [0.0] * len(q)
        if not active or self._ref is None:
            self._ref, self._ref_d = q.copy(), np.zeros_like(q)
            self._integral = [0.0] * len(q)
            if not active:
                self._goal = None
                self._profile = None
                self.mode = "hold"
                return True
        return False

    def _next_reference(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        # the reference law keeps arrays (_follow_arm, update, hold): only the fast law's are lists
        assert isinstance(self._ref, np.ndarray) and isinstance(self._ref_d, np.ndarray)
        if self.mode == "move" and self._profile is not None:
            moved, moved_d = self._move_reference(self._ref, dt, self._elbow_speed_reference)
            return np.asarray(moved, dtype=float), np.asarray(moved_d, dtype=float)
        goal = self._ref
        self.stale = False
        if self.mode == "follow" and self._goal is not None:
            if control.target_fresh(self._target_stamp, self._clock(), self.target_timeout):
                goal = self._goal
            else:  # no directional point for too long: hold where the reference is
                self.stale = True
                goal = self._ref
        vmax, amax = self.joint_vmax, control.ATTRACTOR_AMAX
        if np.abs(goal - self._ref).max() > self.far_goal:  # a big move (from home to the table): slowly
            vmax, amax = min(vmax, control.MOVE_VMAX), min(amax, control.MOVE_AMAX)
        ref, ref_d = control.attractor_step(
            self._ref, self._ref_d, goal, dt, self.attractor_kp, vmax=vmax, amax=amax, limits=self.limits
        )
        return self._limit_cartesian_speed(self._ref, ref, ref_d, dt)

    def _limit_cartesian_speed(
        self, prev: np.ndarray, ref: np.ndarray, ref_d: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Slow the reference down where the elbow or the point 0.35 m beyond it (where the safety module
        measures, docs/wam-model.md §2.4) would move faster than ``cartesian_vmax``."""
        if self.model == "wam4" and len(ref) < 4:
            return ref, ref_d
        a0, b0 = elbow_points(prev)
        a1, b1 = elbow_points(ref)
        speed = max(np.linalg.norm(a1 - a0), np.linalg.norm(b1 - b0)) / dt
        if speed <= self.cartesian_vmax:
            return ref, ref_d
        s = self.cartesian_vmax / speed
        return prev + s * (ref - prev), s * ref_d

    # -- the fast law: the steps of update(), _next_reference() and _limit_cartesian_speed() in floats ------
    # Its reference and rate are lists of floats in _ref / _ref_d (ndarrays where the other code put them:
    # activation, hold()); every writer replaces them, none mutates them in place.
    def _update_fast(self, q: np.ndarray, qd: np.ndarray, dt: float, active: bool) -> np.ndarray:
        gravity = self._gravity_floats(q)
        with self._lock:
            if self._follow_arm(q, active):
                return np.array(gravity)
            law, lower, upper = self._law_constants()
            prev = self._ref
            assert prev is not None
            step, step_d = self._next_reference_fast(dt, lower, upper)
            kept, kept_d = self._above_floor(prev, step, step_d, self._tool_height_fast)
            ref, ref_d = _floats(kept), _floats(kept_d)
            self._ref, self._ref_d = ref, ref_d  # lists: see above
            # With the lock still held: hold() may drop the integral from another thread meanwhile.
            tau, saturated, self._integral = control.joint_torques_floats(
                q.tolist(), qd.tolist(), ref, ref_d, gravity, law, _floats(self._integral), dt
            )
        self._saturated = saturated  # an array only when someone asks (saturated)
        return np.array(tau)

    def _law_constants(self) -> tuple[control.LawFloats, list[float], list[float]]:
        """Gains, clamps and soft limits as floats, rebuilt when ``gains`` or ``limits`` change."""
        key, law = self._law_for, self._law
        if law is None or key is None or key[0] is not self.gains or key[1] is not self.limits:
            g = self.gains
            law = self._law = (
                g.law_floats(TORQUE_LIMIT[: g.n]),
                np.asarray(self.limits[0], dtype=float).tolist(),
                np.asarray(self.limits[1], dtype=float).tolist(),
            )
            self._law_for = (g, self.limits)
        return law

    def _next_reference_fast(
        self, dt: float, lower: list[float], upper: list[float]
    ) -> tuple[list[float], list[float]]:
        assert self._ref is not None and self._ref_d is not None
        if self.mode == "move" and self._profile is not None:
            return self._move_reference(_floats(self._ref), dt, self._elbow_speed_fast)
        prev, prev_d = _floats(self._ref), _floats(self._ref_d)
        goal = prev
        self.stale = False
        if self.mode == "follow" and self._goal is not None:
            if control.target_fresh(self._target_stamp, self._clock(), self.target_timeout):
                goal = self._goal.tolist()
            else:  # no directional point for too long: hold where the reference is
                self.stale = True
        vmax, amax = self.joint_vmax, control.ATTRACTOR_AMAX
        far = 0.0 if goal is prev else control.max_abs_difference(goal, prev)
        if far > self.far_goal:  # a big move (from home to the table): slowly
            vmax, amax = min(vmax, control.MOVE_VMAX), min(amax, control.MOVE_AMAX)
        ref, ref_d = control.attractor_step_floats(prev, prev_d, goal, dt, self.attractor_kp, vmax, amax, lower, upper)
        return self._limit_cartesian_speed_fast(prev, ref, ref_d, dt)

    def _limit_cartesian_speed_fast(
        self, prev: list[float], ref: list[float], ref_d: list[float], dt: float
    ) -> tuple[list[float], list[float]]:
        """:meth:`_limit_cartesian_speed` without its kinematics where they cannot change the result: a slow
        step (:func:`control.elbow_step_bound` well below the cap) passes unchecked, and the previous
        reference's points come from the last cycle, kept with the very list that became _ref (never
        mutated: a reference from elsewhere misses the cache)."""
        if self.model == "wam4" and len(ref) < 4:
            return ref, ref_d
        levers = self._levers
        if levers is not None and control.elbow_step_bound(prev, ref, levers) < CAP_FREE * self.cartesian_vmax * dt:
            return ref, ref_d  # the points cannot move fast enough to be capped: no need to know where they are
        cached = self._prev_points
        points0 = cached[1] if cached is not None and cached[0] is prev else self._elbow_floats(prev)
        points1 = self._elbow_floats(ref)
        speed = control.elbow_speed(points0, points1, dt)
        if speed <= self.cartesian_vmax:
            self._prev_points = (ref, points1)  # ref becomes _ref: the next cycle's previous reference
            return ref, ref_d
        return control.scale_step(prev, ref, ref_d, self.cartesian_vmax / speed)

    # -- what every motion obeys: the Cartesian cap on moves, the floor on every step (both laws) ----------
    def _move_reference(
        self, prev: JointVector, dt: float, step_speed: Callable[[JointVector, list[float], float], float]
    ) -> tuple[list[float], list[float]]:
        """The move's next reference (lock held): its profile advanced by the clock's time since the last
        cycle, or by less where the elbow points would outrun ``cartesian_vmax``: the move is slowed along
        its path, never bent off it, and still ends at its goal."""
        profile = self._profile
        assert profile is not None
        now = self._clock()
        elapsed = max(now - self._profile_at, 0.0)
        self._profile_at = now
        tau0 = self._profile_tau
        scale = 1.0
        ref, ref_d = control.sample_floats(profile, tau0 + elapsed)
        for _ in range(4):  # the elbow's step is nearly linear in the profile's: one or two rounds
            speed = step_speed(prev, ref, dt)
            if speed <= self.cartesian_vmax:
                break
            scale *= self.cartesian_vmax / speed * (1.0 - 1e-6)
            ref, ref_d = control.sample_floats(profile, tau0 + scale * elapsed)
        self._profile_tau = tau = tau0 + scale * elapsed
        if tau >= profile.duration:
            self.mode, self._profile = "hold", None
        return ref, [scale * v for v in ref_d]

    def _elbow_speed_reference(self, prev: JointVector, ref: list[float], dt: float) -> float:
        if len(ref) < 4:
            return 0.0
        a0, b0 = elbow_points(np.array(prev))
        a1, b1 = elbow_points(np.array(ref))
        return float(max(np.linalg.norm(a1 - a0), np.linalg.norm(b1 - b0)) / dt)

    def _elbow_speed_fast(self, prev: JointVector, ref: list[float], dt: float) -> float:
        if len(ref) < 4:
            return 0.0
        before = _floats(prev)
        levers = self._levers
        if levers is not None and control.elbow_step_bound(before, ref, levers) < CAP_FREE * self.cartesian_vmax * dt:
            return 0.0  # cannot reach the cap
        return control.elbow_speed(self._elbow_floats(before), self._elbow_floats(ref), dt)

    def _above_floor(
        self, prev: JointVector, ref: JointVector, ref_d: JointVector, height: Callable[[JointVector], float]
    ) -> tuple[JointVector, JointVector]:
        """*ref* unless it takes the tool below the floor, lower than *prev* had it: then *prev*, at rest (the
        arm stops at the table; a move ends there). The exact height is computed only when a bound on the
        tool's travel since the last exact one (``Σ |Δq_i|·r_i``) could reach the floor."""
        bound = 0.0
        for a, b, r in zip(_floats(ref), _floats(prev), self._tool_levers, strict=True):
            bound += (a - b if a >= b else b - a) * r
        known = self._floor_slack
        if known is not None and known[0] is prev and known[1] - bound > 0.0:
            self._floor_slack = (ref, known[1] - bound)
            return ref, ref_d
        z = height(ref)
        if z >= self.floor or z >= height(prev):
            self._floor_slack = (ref, z - self.floor)
            return ref, ref_d
        self.floor_stops += 1
        self._floor_slack = None
        if self.mode == "move":
            self.mode, self._profile = "hold", None
        return prev, (np.zeros_like(prev) if isinstance(prev, np.ndarray) else [0.0] * len(prev))

    def _tool_height_reference(self, q: JointVector) -> float:
        return float(kinematics.tool_position(np.asarray(q, dtype=float), self.model)[2]) + SHOULDER_HEIGHT

    def _tool_height_fast(self, q: JointVector) -> float:
        return float(np.asarray(self.dynamics.tool_position(np.asarray(q, dtype=float)))[2]) + SHOULDER_HEIGHT

    def _gravity_floats_of(self, q: np.ndarray) -> list[float]:
        return np.asarray(self.dynamics.gravity(q), dtype=float).tolist()

    def _elbow_floats_of(self, q: list[float]) -> list[float]:
        elbow, beyond = self.dynamics.elbow_points(q)
        return [*np.asarray(elbow).tolist(), *np.asarray(beyond).tolist()]

    @property
    def saturated(self) -> np.ndarray:
        """Per joint, whether the last cycle's PD or total torque was clamped (``control.joint_torques``)."""
        return np.array(self._saturated, dtype=bool)

    @saturated.setter
    def saturated(self, value: np.ndarray) -> None:
        self._saturated = value

    def reference(self) -> np.ndarray | None:
        with self._lock:
            return None if self._ref is None else np.array(self._ref, dtype=float)

    def integral(self) -> np.ndarray:
        """The integral torque [N·m] the next cycle adds (zeros after any reset: hold, activation, inactive)."""
        with self._lock:
            return np.array(self._integral, dtype=float)


def _floats(values: JointVector) -> list[float]:
    """*values* as a list of floats: itself if it is one already (the fast law's state), else a new one."""
    return values if isinstance(values, list) else values.tolist()
