"""A synthetic user in front of the depth camera: SkeletonFrames at 30 Hz from a scripted, seeded person.

The user stands 2.1–2.5 m in front of the camera and watches the arm with the hands low. When the tool
they see (:meth:`SyntheticUser.observe_tool`) comes within their lead distance of the first bottle they
raise the right hand above the head and hold it, take the steering-wheel posture (both hands in front at
chest height, 0.35 m apart), steer — the hands move by ``camera_to_robot⁻¹ @ intended tool displacement``
(eq. 2), both together in the single task, right hand → arm 1 and left hand → arm 2 in the dual task —,
raise the right hand straight up again (so only the robot's height axis sees it) and return to idle.

The intervention comes from :mod:`.user_model` (the same draws as :func:`~.user_model.plan_task` with
``np.random.default_rng(seed)``); the pose from a simple anthropometric body with two-link arms.
Camera frame = OpenNI world, metres, mirror off: x to the camera's right seen from behind it, y up, z away
from the camera; the user faces the camera, so the user's right hand is on the camera's −x side.
Nothing here sleeps or keeps time: the caller's clock drives :meth:`~SyntheticUser.step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from wamrt.backends.user.model import (
    HOLD_S,
    PathIntent,
    Skill,
    Steering,
    Timeline,
    Timing,
    as_skill,
    draw_orientation,
    draw_path,
    draw_timing,
    min_jerk,
    timeline,
    together,
    tremor,
)
from wamrt.drivers.skeleton.tracker import RaiseDetector
from wamrt.messages import GestureEvent, SkeletonFrame, SkeletonJoint
from wamrt.task import Task
from wamrt.task import task as task_named

Phase = Literal["watching", "raising", "posture", "steering", "releasing", "done"]
PHASES: tuple[Phase, ...] = ("watching", "raising", "posture", "steering", "releasing", "done")
CAMERA_HEIGHT_M = 1.4  # the camera looks horizontally from this height above the floor
RIGHT = np.array([-1.0, 0.0, 0.0])  # the user's right, in the camera frame (user faces the camera, mirror off)
UP = np.array([0.0, 1.0, 0.0])
FORWARD = np.array([0.0, 0.0, -1.0])  # from the user towards the camera
WHEEL_HALF_M = 0.175  # half the distance between the hands on the wheel
WHEEL_FORWARD_M = 0.36  # hands in front of the body's centre plane
RAISED_ABOVE_HEAD_M = 0.3  # raised hand centre above the head centre (stop gesture)
RELEASE_ABOVE_HEAD_M = 0.24  # ... for the release gesture, raised straight up from the wheel
SWAY = 0.7  # part of the hands' steering displacement the body follows (leaning, side-stepping)
LEAN = 0.6  # part of the shoulder-to-hand distance the body leans to raise the hand straight up


@dataclass(frozen=True)
class BodyParams:
    """The user's size and where they stand (camera frame)."""

    height: float = 1.75
    x: float = 0.0  # body centre, lateral
    distance: float = 2.3  # depth of the body's centre plane
    floor_y: float = -CAMERA_HEIGHT_M

    @classmethod
    def draw(cls, rng: np.random.Generator, camera_height: float = CAMERA_HEIGHT_M) -> BodyParams:
        return cls(
            height=float(rng.uniform(1.62, 1.88)),
            x=float(rng.normal(0.0, 0.08)),
            distance=float(rng.uniform(2.1, 2.5)),
            floor_y=-camera_height,
        )

    @property
    def upper_arm(self) -> float:
        return 0.186 * self.height

    @property
    def forearm(self) -> float:
        """Elbow to the hand's centre."""
        return 0.146 * self.height + 0.045

    def local(self, right: float, up: float, forward: float, root: np.ndarray) -> np.ndarray:
        """Camera-frame point of body-local coordinates (towards the user's right, up from the floor, forward)."""
        return root + right * RIGHT + up * UP + forward * FORWARD

    def trunk(self, root: np.ndarray) -> dict[str, np.ndarray]:
        """Head, neck, torso, shoulders and hips for the body standing at *root* (floor point under its centre)."""
        h = self.height
        return {
            "head": self.local(0.0, 0.935 * h, 0.01, root),
            "neck": self.local(0.0, 0.865 * h, 0.0, root),
            "torso": self.local(0.0, 0.675 * h, 0.0, root),
            "right_shoulder": self.local(0.129 * h, 0.818 * h, 0.0, root),
            "left_shoulder": self.local(-0.129 * h, 0.818 * h, 0.0, root),
            "right_hip": self.local(0.09 * h, 0.53 * h, 0.0, root),
            "left_hip": self.local(-0.09 * h, 0.53 * h, 0.0, root),
        }


def elbow_position(
    shoulder: np.ndarray, hand: np.ndarray, upper: float, fore: float, pole: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Two-link arm: (elbow, reachable hand) with the elbow bent towards *pole*; the hand is pulled in if the
    arm cannot reach it."""
    d = hand - shoulder
    dist = float(np.linalg.norm(d))
    axis = d / dist if dist > 1e-9 else -UP
    reach = float(np.clip(dist, abs(upper - fore) + 1e-3, upper + fore - 1e-3))
    hand = shoulder + axis * reach
    a = (upper**2 - fore**2 + reach**2) / (2.0 * reach)
    r = math.sqrt(max(upper**2 - a**2, 0.0))
    q = pole - (pole @ axis) * axis
    nq = float(np.linalg.norm(q))
    q = q / nq if nq > 1e-9 else np.cross(axis, RIGHT) / max(float(np.linalg.norm(np.cross(axis, RIGHT))), 1e-9)
    return shoulder + a * axis + r * q, hand


@dataclass(frozen=True)
class UserTruth:
    """What the synthetic user really does at time ``t``: exact joints (camera frame, no tracking noise)."""

    t: float
    phase: Phase
    joints: dict[str, np.ndarray]
    hand_above_head: bool  # the right hand is clearly above the head (geometrically)
    posture_ready: bool  # in the wheel posture (holding it, steering, or at the end of the detour)
    following: bool  # after the FSM's posture window, until the release: the hands drive the tools
    tool: dict[str, np.ndarray] = field(default_factory=dict)  # intended tool position per arm while following

    def skeleton(self, source: str = "synthetic:truth", frame: int = 0) -> SkeletonFrame:
        joints = {k: SkeletonJoint(x=float(p[0]), y=float(p[1]), z=float(p[2])) for k, p in self.joints.items()}
        return SkeletonFrame(source=source, frame=frame, stamp=self.t, joints=joints)


class SyntheticUser:
    """One scripted user, one intervention per trial (:meth:`new_trial` for the next), deterministic given the
    seed and the inputs."""

    def __init__(
        self,
        task: Task | str = "single",
        skill: Skill | str | float = "practised",
        seed: int = 0,
        *,
        hold_s: float = HOLD_S,
        camera_height: float = CAMERA_HEIGHT_M,
        body: BodyParams | None = None,
        source: str = "synthetic",
        habit: int = 1,
    ) -> None:
        self.task = task_named(task) if isinstance(task, str) else task
        self.skill = as_skill(skill)
        self.seed = int(seed)
        self.habit = 1 if habit >= 0 else -1  # the side of the first pass this user prefers (draw_orientation)
        self.hold_s = hold_s
        self.source = source
        self.body = body or BodyParams.draw(np.random.default_rng([self.seed, 1]), camera_height)
        self._rng = np.random.default_rng(self.seed)
        self._idle_phase = np.random.default_rng([self.seed, 2]).uniform(0.0, 2.0 * math.pi, 4)
        self.trial = -1
        self.new_trial()

    # -- state ---------------------------------------------------------------------------------------

    def new_trial(self) -> None:
        """Forget the last intervention and watch again, with fresh draws (the next trial of the same person)."""
        self.trial += 1
        self.timing: Timing = draw_timing(self.skill, self._rng, self.hold_s)
        orient = draw_orientation(self.skill, self._rng, self.habit)  # one per trial, both hands
        self.intents: dict[str, PathIntent] = {a.arm: draw_path(self.skill, self._rng, orient) for a in self.task.arms}
        self.timeline: Timeline | None = None
        self.steering: dict[str, Steering] | None = None
        self._observed: dict[str, tuple[float, np.ndarray]] = {}
        self._detector = RaiseDetector(hold_s=self.hold_s)
        self._events: list[GestureEvent] = []
        self._frame = 0
        self._last_t = -math.inf
        self.last_truth: UserTruth | None = None  # of the last step

    @property
    def phase(self) -> Phase:
        """The phase at the last stepped time."""
        return self._phase(self._last_t)

    def _phase(self, t: float) -> Phase:
        tl = self.timeline
        if tl is None or t < tl.raise_start:
            return "watching"
        if t < tl.lower_start:
            return "raising"
        if t < tl.steer:
            return "posture"
        if t < tl.release_start:
            return "steering"
        if t < tl.done:
            return "releasing"
        return "done"

    # -- inputs --------------------------------------------------------------------------------------

    def observe_tool(self, arm: str, xy: np.ndarray, t: float) -> None:
        """The user sees *arm*'s tool at *xy* (its robot frame) at time *t*; may decide to intervene."""
        a = self.task.arm(arm)
        xy = np.asarray(xy, dtype=float)[:2]
        self._observed[arm] = (float(t), xy)
        if self.timeline is None:
            u = np.subtract(a.end, a.start)
            gap = float((a.bottle_xy[0] - xy) @ (u / np.linalg.norm(u)))
            if gap <= self.timing.lead_m:
                self.decide(t)

    def decide(self, t: float) -> None:
        """Decide to stop the robot at *t* (what the tool observation does; callable directly)."""
        if self.timeline is None:
            self.timeline = timeline(self.timing, float(t), motion_s=5.0, hold_s=self.hold_s)

    # -- the pose ------------------------------------------------------------------------------------

    def _plan_steering(self) -> None:
        tl = self.timeline
        assert tl is not None
        rate = self.task.rate_hz
        t_gesture = tl.raise_start + self.timing.detect_delay_s(self.hold_s)
        starts = []
        for a in self.task.arms:
            if a.arm in self._observed:
                starts.append(self._observed[a.arm][1])
            else:
                starts.append(a.line(self.task.n_points)[min(int(t_gesture * rate), self.task.n_points - 1)])
        intents = [self.intents[a.arm] for a in self.task.arms]
        steerings = together(list(self.task.arms), starts, intents, self.skill, self.timing.settle_s)
        steering: dict[str, Steering] = {a.arm: st for a, st in zip(self.task.arms, steerings, strict=True)}
        self.steering = steering
        motion = max(s.motion_s for s in steering.values())
        self.timeline = timeline(self.timing, tl.decide, motion, self.hold_s)

    def _advance(self, t: float) -> None:
        if self.timeline is not None and self.steering is None and t >= self.timeline.posture:
            self._plan_steering()

    def _hand_displacements(self, tau: float) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Camera-frame displacement of the (right, left) hands *tau* s after p_h0 (only tremor before the
        steering is planned), and the intended tools."""
        disp: dict[str, np.ndarray] = {}
        tools: dict[str, np.ndarray] = {}
        for a in self.task.arms:
            if self.steering is None:
                i = self.intents[a.arm]
                robot = tremor(i.tremor_freq, i.tremor_amp, i.tremor_phase, np.array(tau))
            else:
                s = self.steering[a.arm]
                robot = np.concatenate([s.displacement(np.array(tau)), s.tremor(np.array(tau))[2:]])
                tools[a.arm] = s.start + robot[:2]
            disp[a.arm] = np.linalg.solve(np.asarray(a.camera_to_robot, dtype=float), robot)
        arms = [a.arm for a in self.task.arms]
        right = disp[arms[0]]
        left = disp[arms[1]] if len(arms) > 1 else right
        return right, left, tools

    def _sway(self, t: float) -> np.ndarray:
        """The body's slow idle sway (mm-scale)."""
        ph = self._idle_phase
        return 0.004 * np.array([math.sin(0.7 * t + ph[0]), 0.0, math.sin(0.5 * t + ph[1])])

    def _within_reach(self, root: np.ndarray, right: np.ndarray, left: np.ndarray) -> np.ndarray:
        """Step the body towards a hand it could not reach with the arm 97 % stretched (the hands stay put)."""
        b = self.body
        reach = 0.97 * (b.upper_arm + b.forearm)
        for _ in range(3):
            trunk = b.trunk(root)
            worst = np.zeros(3)
            for hand, shoulder in ((right, trunk["right_shoulder"]), (left, trunk["left_shoulder"])):
                d = hand - shoulder
                excess = float(np.linalg.norm(d)) - reach
                flat = d * np.array([1.0, 0.0, 1.0])
                if excess > 0 and np.linalg.norm(flat) > 1e-6:
                    worst = worst + 1.2 * excess * flat / np.linalg.norm(flat)
            if not worst.any():
                break
            root = root + worst
        return root

    def truth_at(self, t: float) -> UserTruth:
        """The exact pose at *t* (after the inputs given so far)."""
        self._advance(t)
        b = self.body
        h = b.height
        tl = self.timeline
        phase = self._phase(t)
        root0 = np.array([b.x, b.floor_y, b.distance])
        root = root0 + self._sway(t)
        root_p = root0 + self._sway(tl.posture) if tl is not None else root  # hands held from the posture on
        trunk0 = b.trunk(root)
        head_y = trunk0["head"][1] - b.floor_y

        def hand_key(kind: str, side: float, r: np.ndarray) -> np.ndarray:
            if kind == "low":
                breathe = 0.01 * math.sin(0.9 * t + self._idle_phase[2 + (side < 0)])
                return b.local(side * (0.129 * h + 0.05), 0.5 * h + breathe, 0.08, r)
            if kind == "raised":
                return b.local(side * (0.129 * h + 0.1), head_y + RAISED_ABOVE_HEAD_M, 0.06, r)
            return b.local(side * WHEEL_HALF_M, 0.818 * h - 0.22, WHEEL_FORWARD_M, r)

        right = hand_key("low", 1.0, root)
        left = hand_key("low", -1.0, root)
        tools: dict[str, np.ndarray] = {}
        if tl is not None and phase != "watching":
            if t < tl.lower_start:  # raise the right hand and hold it up
                s = float(min_jerk(np.array((t - tl.raise_start) / self.timing.raise_s)))
                right = (1 - s) * hand_key("low", 1.0, root) + s * hand_key("raised", 1.0, root)
            elif t < tl.posture:  # to the wheel (the tremor is there before the hands arrive)
                s = float(min_jerk(np.array((t - tl.lower_start) / self.timing.posture_s)))
                d_right, d_left, _ = self._hand_displacements(t - tl.follow)
                right = (1 - s) * hand_key("raised", 1.0, root) + s * (hand_key("wheel", 1.0, root_p) + d_right)
                left = (1 - s) * hand_key("low", -1.0, root) + s * (hand_key("wheel", -1.0, root_p) + d_left)
            else:  # hold the wheel until the FSM took p_h0, steer, hold
                tau = min(t, tl.release_start) - tl.follow
                d_right, d_left, tools = self._hand_displacements(tau)
                if t < tl.follow:
                    tools = {}
                shift = SWAY * 0.5 * (d_right + d_left) * np.array([1.0, 0.0, 1.0])
                # pulling a hand back (camera +z), the user steps back with it: no hand comes nearer the body
                shift[2] = max(shift[2], float(d_right[2]), float(d_left[2]))
                right = hand_key("wheel", 1.0, root_p) + d_right
                left = hand_key("wheel", -1.0, root_p) + d_left
                root = root + shift
                if t >= tl.release_start:  # straight up (the body leans under the hand), then both hands down
                    s = float(min_jerk(np.array((t - tl.release_start) / self.timing.raise_s)))
                    s_down = float(min_jerk(np.array((t - tl.release_lower) / self.timing.lower_s)))
                    lean = LEAN * (right - b.trunk(root)["right_shoulder"]) * np.array([1.0, 0.0, 1.0])
                    root = root + s * (1.0 - s_down) * lean
                    up = right.copy()
                    up[1] = trunk0["head"][1] + RELEASE_ABOVE_HEAD_M
                    right = (1 - s) * right + s * up
                    if t >= tl.release_lower:
                        right = (1 - s_down) * right + s_down * hand_key("low", 1.0, root)
                        left = (1 - s_down) * left + s_down * hand_key("low", -1.0, root)
                    if phase != "steering":
                        tools = {}
        root = self._within_reach(root, right, left)
        joints = b.trunk(root)
        pole_r = -UP + 0.6 * RIGHT - 0.3 * FORWARD
        pole_l = -UP - 0.6 * RIGHT - 0.3 * FORWARD
        joints["right_elbow"], joints["right_hand"] = elbow_position(
            joints["right_shoulder"], right, b.upper_arm, b.forearm, pole_r
        )
        joints["left_elbow"], joints["left_hand"] = elbow_position(
            joints["left_shoulder"], left, b.upper_arm, b.forearm, pole_l
        )
        above = joints["right_hand"][1] - joints["head"][1] >= self._detector.up_m
        ready = tl is not None and tl.posture <= t < tl.release_start
        following = tl is not None and tl.follow <= t < tl.release_start
        return UserTruth(float(t), phase, joints, bool(above), bool(ready), bool(following), tools)

    # -- output --------------------------------------------------------------------------------------

    def _noisy(self, truth: UserTruth, frame: int) -> SkeletonFrame:
        rng = np.random.default_rng([self.seed, 3, self.trial, round(truth.t * 1e6) & 0xFFFFFFFFFFFF])
        noise = rng.normal(0.0, self.skill.noise_m, (len(truth.joints), 3))
        joints = {
            k: SkeletonJoint(x=float(p[0] + e[0]), y=float(p[1] + e[1]), z=float(p[2] + e[2]))
            for (k, p), e in zip(truth.joints.items(), noise, strict=True)
        }
        return SkeletonFrame(
            source=self.source, frame=frame, stamp=truth.t, joints=joints, right_hand_raised=self._detector.raised
        )

    def frame_at(self, t: float) -> SkeletonFrame:
        """The skeleton frame at *t* (tracking noise included) without advancing the frame counter or gestures."""
        return self._noisy(self.truth_at(t), self._frame)

    def step(self, t: float) -> SkeletonFrame:
        """The next frame at *t* (non-decreasing): advances the frame counter and the gesture detector."""
        if t < self._last_t:
            raise ValueError(f"time went backwards: {t} < {self._last_t}")
        truth = self.truth_at(t)
        self._last_t = float(t)
        self.last_truth = truth
        j = truth.joints
        gesture = self._detector.update(t, j["right_hand"][1], j["head"][1], 1.0)
        self._frame += 1
        if gesture is not None:
            self._events.append(GestureEvent(source=self.source, gesture=gesture, frame=self._frame, stamp=float(t)))
        return self._noisy(truth, self._frame)

    def pop_events(self) -> list[GestureEvent]:
        """Gesture events since the last call (right hand raised after the hold time / lowered)."""
        out, self._events = self._events, []
        return out
