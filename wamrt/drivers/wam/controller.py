"""The arm's controller: what the control loop calls every cycle, and what commands change.

Modes: ``hold`` (keep the reference where it is), ``follow`` (the second-order attractor of eq. 1 towards
the IK of the latest directional point; a stale point means hold), ``move`` (a synchronised trapezoidal
joint profile, e.g. home). Torques are gravity compensation plus joint PD with libbarrett's gains, the PD
part clamped to control_signal_limit and the total to the joint torque limits
(:func:`~wamrt.drivers.wam.control.joint_torques`). While the safety module is not active, the reference
tracks the measured position, so activation holds the arm where it is.

Commands come from other threads (zenoh callbacks, the node); the loop thread calls :meth:`update`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from wamrt.drivers.kinematics import elbow_points, gravity_torques
from wamrt.drivers.puck.units import Model
from wamrt.drivers.wam import control
from wamrt.drivers.wam_params import arm_params

Mode = Literal["hold", "follow", "move"]


@dataclass
class TargetReport:
    accepted: bool
    clamped: bool
    point: np.ndarray  # as used (robot frame), after the workspace clamp


class ArmController:
    def __init__(
        self,
        model: Model = "wam7w",
        *,
        gains: control.Gains | None = None,
        attractor_kp: float = control.ATTRACTOR_KP,
        joint_vmax: float = control.ATTRACTOR_VMAX,
        cartesian_vmax: float = 0.25,  # m/s at the elbow points: well below the module's VL1 (0.5), VL2 (1.0)
        target_timeout: float = 0.5,
        far_goal: float = 0.5,  # rad: a goal further than this from the reference is approached at moveTo's
        # 0.5 rad/s and 0.5 rad/s² (a big move passes the shoulder singularity at J2 = 0 on its way to the table)
        workspace: control.Workspace = control.TABLE_WORKSPACE,
        clock=time.monotonic,  # type: ignore[no-untyped-def]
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
        self._lock = threading.Lock()
        self.mode: Mode = "hold"
        self._ref: np.ndarray | None = None
        self._ref_d: np.ndarray | None = None
        self._goal: np.ndarray | None = None
        self._target_stamp: float | None = None
        self._profile: control.Profile | None = None
        self._profile_t0 = 0.0
        self.stale = False
        self.saturated = np.zeros(len(self.home), dtype=bool)
        self.last_q: np.ndarray | None = None

    # -- commands (any thread) -------------------------------------------------------------------
    def set_point(self, point: np.ndarray) -> TargetReport:
        """A directional point (robot frame, metres): follow the IK of it (clamped to the workspace)."""
        clamped_point, clamped = control.clamp_to_workspace(np.asarray(point, dtype=float), self.workspace)
        with self._lock:
            q_now = self.last_q if self.last_q is not None else self.home
            previous = self._goal
        # IK outside the lock: the loop thread takes it every cycle and must never wait for a solver.
        goal, ok = control.goal_from_point(clamped_point, self.model, q_now, previous)
        with self._lock:
            if ok:
                self._goal = goal
                self._target_stamp = self._clock()
                if self.mode != "follow":
                    self.mode = "follow"
                    self._profile = None
        return TargetReport(bool(ok), bool(clamped), clamped_point)

    def hold(self) -> None:
        with self._lock:
            self.mode = "hold"
            self._profile = None
            if self._ref_d is not None:
                self._ref_d = np.zeros_like(self._ref_d)

    def move_to(self, q: np.ndarray, vmax: float = 0.3, amax: float = control.MOVE_AMAX) -> float:
        """A trapezoidal joint move from the current reference to *q*; returns its duration."""
        q = np.clip(np.asarray(q, dtype=float), *self.limits)
        with self._lock:
            start = self._ref if self._ref is not None else (self.last_q if self.last_q is not None else self.home)
            self._profile = control.trapezoid(start, q, vmax, amax)
            self._profile_t0 = self._clock()
            self.mode = "move"
            return self._profile.duration

    # -- the loop (its thread) --------------------------------------------------------------------
    def update(self, q: np.ndarray, qd: np.ndarray, dt: float, active: bool) -> np.ndarray:
        gravity = gravity_torques(q, self.model)
        with self._lock:
            self.last_q = q
            if not active or self._ref is None:  # no windup: the reference sits on the arm
                self._ref, self._ref_d = q.copy(), np.zeros_like(q)
                if not active:
                    self._goal = None
                    self._profile = None
                    self.mode = "hold"
                    return gravity
            ref, ref_d = self._next_reference(q, dt)
            self._ref, self._ref_d = ref, ref_d
        tau, self.saturated = control.joint_torques(q, qd, ref, ref_d, self.gains, gravity)
        return tau

    def _next_reference(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        assert self._ref is not None and self._ref_d is not None
        if self.mode == "move" and self._profile is not None:
            t = self._clock() - self._profile_t0
            ref, ref_d = control.sample(self._profile, t)
            if t >= self._profile.duration:
                self.mode, self._profile = "hold", None
            return ref, ref_d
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
        measures, wam-model.md §2.4) would move faster than ``cartesian_vmax``."""
        if self.model == "wam4" and len(ref) < 4:
            return ref, ref_d
        a0, b0 = elbow_points(prev)
        a1, b1 = elbow_points(ref)
        speed = max(np.linalg.norm(a1 - a0), np.linalg.norm(b1 - b0)) / dt
        if speed <= self.cartesian_vmax:
            return ref, ref_d
        s = self.cartesian_vmax / speed
        return prev + s * (ref - prev), s * ref_d

    def reference(self) -> np.ndarray | None:
        with self._lock:
            return None if self._ref is None else self._ref.copy()
