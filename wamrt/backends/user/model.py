"""The user's intervention at trajectory level: when they stop the robot and how they steer it (pure, seeded).

A :class:`Skill` says how a person behaves, from a first-time user to a practised one. From it and a random
generator, :func:`plan_task` draws one intervention per arm of a task: the user decides to stop the robot
when its tool comes within ``lead_m`` of the first bottle, raises the right hand after a reaction delay, the
robot stops when the raise has been seen for the gesture's hold time (the cut point ``I_cut``), the user takes
the wheel posture and steers the tool around the bottles with minimum-jerk sub-movements through via points
outward from them (with overshoot and corrections after a visuomotor latency, tremor and tracking noise), and
hands control back near the line past the last bottle. :func:`corrected_sample` turns this into the
three-segment trajectory Algorithm 1 records when the robot follows the hands instantly.

Positions are (x, y) in each arm's robot frame (:mod:`wamrt.task`); times in seconds; indices count the
10 Hz directional points of the nominal line. The synthetic user (:mod:`.synthetic`) uses the same draws and
the same steering functions, so the offline plan and the rendered user agree.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np

from wamrt.task import POSTURE_WINDOW_S, ArmTask, Task, nearest_after, shared_connect

RAISE_DETECT_FRACTION = 0.72  # part of the raise after which the hand is "clearly above the head" (measured)
HOLD_S = 0.5  # the gesture's hold time (the tracker's default)


@dataclass(frozen=True)
class Skill:
    """How one person intervenes. Distances in metres, times in seconds; ``*_sd`` are standard deviations."""

    name: str
    lead_m: float  # tool-to-first-bottle distance along the line at which they decide to stop the robot
    lead_sd_m: float
    reaction_s: float  # decision -> hand starts going up
    raise_s: float  # hand from low to above the head
    hold_s: float  # hand held above the head (must exceed the gesture's hold time)
    posture_s: float  # from lowering the hand to the wheel posture
    settle_s: float  # still in the posture after the FSM took p_h0, before steering
    end_dwell_s: float  # still at the end of the detour before raising the hand again
    lower_s: float  # hands back down after the release
    margin_m: float  # lateral distance from the bottle centres they aim for
    margin_sd_m: float
    wide_p: float  # probability of a long detour
    wide_m: float  # mean extra lateral excursion of a long detour
    approach_m: float  # how far before the first bottle they are out at full margin
    rejoin_m: float  # how far past the exit via point they come back to the line (the return leg's run)
    rejoin_sd_m: float
    offset_sd_m: float  # lateral error of the end point
    speed_mps: float  # mean speed of a sub-movement
    blend_s: float  # the next sub-movement starts this long before the previous one ends (0 = one after another)
    overshoot: float  # mean fractional overshoot of a sub-movement, corrected after ``latency_s``
    latency_s: float  # visuomotor delay before a correction
    tremor_m: float  # amplitude of the hand's tremor
    noise_m: float  # tracking noise per sample (sd, per axis)
    timing_sd: float  # relative sd of every duration, per trial
    s_shape_p: float = 1.0  # probability the detour is S-shaped (first bottle on one side, the last on the other)
    switch_p: float = 0.0  # probability a trial's S (or side) is the mirror of the user's habit (changing sides)
    graze_p: float = 0.0  # probability one pass aims too close to its bottle (``graze_m`` from its centre)
    graze_m: float = 0.05  # the lateral distance of such a pass (inside the 0.075 m no-collision zone)
    hesitate_p: float = 0.0  # probability of a hesitation before crossing between the bottles
    hesitate_s: float = 0.8  # mean length of that pause


PRESETS: dict[str, Skill] = {
    "first_time": Skill(
        "first_time",
        lead_m=0.27,
        lead_sd_m=0.06,
        reaction_s=0.6,
        raise_s=0.9,
        hold_s=1.0,
        posture_s=1.1,
        settle_s=0.5,
        end_dwell_s=0.5,
        lower_s=0.9,
        margin_m=0.13,
        margin_sd_m=0.04,
        wide_p=0.2,
        wide_m=0.12,
        approach_m=0.03,
        rejoin_m=0.16,
        rejoin_sd_m=0.05,
        offset_sd_m=0.02,
        speed_mps=0.08,
        blend_s=0.1,
        overshoot=0.15,
        latency_s=0.3,
        tremor_m=0.003,
        noise_m=0.0015,
        timing_sd=0.2,
        switch_p=0.4,
        graze_p=0.25,
        hesitate_p=0.35,
    ),
    "intermediate": Skill(
        "intermediate",
        lead_m=0.29,
        lead_sd_m=0.035,
        reaction_s=0.45,
        raise_s=0.7,
        hold_s=0.9,
        posture_s=0.9,
        settle_s=0.4,
        end_dwell_s=0.35,
        lower_s=0.8,
        margin_m=0.125,
        margin_sd_m=0.022,
        wide_p=0.06,
        wide_m=0.08,
        approach_m=0.04,
        rejoin_m=0.13,
        rejoin_sd_m=0.025,
        offset_sd_m=0.012,
        speed_mps=0.1,
        blend_s=0.3,
        overshoot=0.08,
        latency_s=0.22,
        tremor_m=0.002,
        noise_m=0.0015,
        timing_sd=0.12,
        switch_p=0.12,
        graze_p=0.06,
        hesitate_p=0.1,
    ),
    "practised": Skill(
        "practised",
        lead_m=0.3,
        lead_sd_m=0.02,
        reaction_s=0.3,
        raise_s=0.55,
        hold_s=0.8,
        posture_s=0.7,
        settle_s=0.3,
        end_dwell_s=0.25,
        lower_s=0.7,
        margin_m=0.125,
        margin_sd_m=0.01,
        wide_p=0.0,
        wide_m=0.05,
        approach_m=0.05,
        rejoin_m=0.1,
        rejoin_sd_m=0.012,
        offset_sd_m=0.006,
        speed_mps=0.12,
        blend_s=0.45,
        overshoot=0.04,
        latency_s=0.15,
        tremor_m=0.001,
        noise_m=0.0015,
        timing_sd=0.06,
    ),
}
# Share of first-time users' trials that knock a bottle (any arm), measured on seeds 0..299 of
# corrected_sample(task, "first_time", default_rng(seed)); tests/backends/user checks other seeds agree.
NOVICE_KNOCK_RATE = {"single": 0.44, "dual": 0.64}
_LADDER = (0.0, 0.5, 1.0)  # familiarity of first_time, intermediate, practised


_BLENDED_FIELDS = tuple(fl.name for fl in fields(Skill) if fl.name != "name")  # every field but the name


def skill_at(familiarity: float) -> Skill:
    """A skill between the presets: 0 = first-time user, 0.5 = intermediate, 1 = practised (piecewise linear)."""
    return _skill_at(float(np.clip(familiarity, 0.0, 1.0)).hex())


@functools.lru_cache(maxsize=1024)
def _skill_at(familiarity_hex: str) -> Skill:
    """:func:`skill_at` of a familiarity in [0, 1] given as :meth:`float.hex` (the exact bits: −0.0 keeps its own
    name). A :class:`Skill` is immutable, so one is built per level and shared."""
    f = float.fromhex(familiarity_hex)
    presets = list(PRESETS.values())
    k = 0 if f <= _LADDER[1] else 1
    w = (f - _LADDER[k]) / (_LADDER[k + 1] - _LADDER[k])
    lo, hi = presets[k], presets[k + 1]
    values = {k: (1.0 - w) * getattr(lo, k) + w * getattr(hi, k) for k in _BLENDED_FIELDS}
    return Skill(name=f"familiarity={f:.2f}", **values)


def as_skill(skill: Skill | str | float) -> Skill:
    """A :class:`Skill`, a preset's name or a familiarity in [0, 1]."""
    if isinstance(skill, Skill):
        return skill
    if isinstance(skill, str):
        try:
            return PRESETS[skill]
        except KeyError:
            raise KeyError(f"unknown skill {skill!r} (presets: {', '.join(PRESETS)})") from None
    return skill_at(float(skill))


# -- draws -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Timing:
    """One trial's timing, shared by both arms (one gesture stops and releases both)."""

    lead_m: float
    reaction_s: float
    raise_s: float
    hold_s: float
    posture_s: float
    settle_s: float
    end_dwell_s: float
    lower_s: float

    def detect_delay_s(self, hold_s: float = HOLD_S) -> float:
        """From the start of a raise to the gesture being recognised (hand clearly up, then held)."""
        return RAISE_DETECT_FRACTION * self.raise_s + hold_s


@dataclass(frozen=True)
class Timeline:
    """Absolute times (s, the caller's clock) of one intervention's phases."""

    decide: float  # the user decides to stop the robot
    raise_start: float  # right hand starts going up
    raised: float  # right hand at the top
    lower_start: float  # hands start moving to the wheel posture
    posture: float  # wheel posture reached
    follow: float  # the FSM's posture window ends: it takes p_h0 and follows the hands from here
    steer: float  # steering motion starts
    release_start: float  # right hand goes up again
    release_raised: float
    release_lower: float  # hands go back down
    done: float

    @property
    def steer_end(self) -> float:
        return self.release_start


def timeline(timing: Timing, t_decide: float, motion_s: float, hold_s: float = HOLD_S) -> Timeline:
    """The phase times of a trial decided at *t_decide* whose steering motion lasts *motion_s*. The user holds
    the posture until the FSM's posture window (from the recognised gesture) has ended, then settles."""
    t1 = t_decide + timing.reaction_s
    t2 = t1 + timing.raise_s
    t3 = t2 + timing.hold_s
    t4 = t3 + timing.posture_s
    tf = max(t1 + timing.detect_delay_s(hold_s) + POSTURE_WINDOW_S, t4)
    t5 = tf + timing.settle_s
    t6 = t5 + motion_s + timing.end_dwell_s
    t7 = t6 + timing.raise_s
    t8 = t7 + timing.hold_s
    return Timeline(t_decide, t1, t2, t3, t4, tf, t5, t6, t7, t8, t8 + timing.lower_s)


@dataclass(frozen=True)
class PathIntent:
    """One arm's random choices for the detour (drawn before the tool position at the cut is known)."""

    margin_in: float  # lateral distance aimed for beside the first bottle
    margin_out: float  # ... beside the last bottle
    approach: float  # full margin this far before the first bottle
    exit: float  # ... until this far past the last bottle
    rejoin: float  # back on the line this far past the exit via point
    offset: float  # lateral error of the end point
    overshoot: np.ndarray  # (3,) fractional overshoot of the three primary sub-movements
    pace: np.ndarray  # (3,) duration factors of the three sub-movements
    tremor_freq: np.ndarray  # (J,) Hz
    tremor_amp: np.ndarray  # (J,) m
    tremor_phase: np.ndarray  # (J, 3) rad, per axis (robot x, y; the third is the hand's height)
    wide: bool
    orient: int = 1  # side of the first pass: +1 the arm's outward normal (:func:`line_frame`), −1 the other
    s_shape: bool = True  # the last bottle on the other side (an S) rather than on the same one
    graze: int = -1  # the pass aimed too close to its bottle: 0 the first, 1 the last, −1 none
    hesitate_s: float = 0.0  # pause before crossing between the bottles (S) or before the last leg


CROSS = 0.4  # an S stays out beside the first bottle for 40 % of the gap to the last, and crosses in the middle 20 %
LEGS = 5  # at most five primary sub-movements: out, beside the first bottle, across, beside the last, back
_TREMOR_WEIGHTS = np.array([1.0, 0.5, 0.25])  # relative amplitudes of the tremor's slow, middle and fast parts


def _pos(rng: np.random.Generator, mean: float, sd: float, lo: float) -> float:
    return max(lo, float(rng.normal(mean, sd)))


def _clip(value: float, lo: float, hi: float) -> float:
    """*value* clipped to [lo, hi] (``np.clip`` of one float, without building arrays)."""
    return min(max(value, lo), hi)


def draw_timing(skill: Skill, rng: np.random.Generator, hold_s: float = HOLD_S) -> Timing:
    """One trial's timing; the posture always comes within the FSM's 2 s of the recognised gesture."""
    jitter: list[float] = np.exp(rng.normal(0.0, skill.timing_sd, 7) - 0.5 * skill.timing_sd**2).tolist()
    raise_s = _clip(skill.raise_s * jitter[1], 0.35, 1.5)
    hold = max(hold_s + 0.25, skill.hold_s * jitter[2])
    slack = POSTURE_WINDOW_S - 0.25 - ((1.0 - RAISE_DETECT_FRACTION) * raise_s + hold - hold_s)
    return Timing(
        lead_m=_pos(rng, skill.lead_m, skill.lead_sd_m, 0.12),
        reaction_s=_clip(skill.reaction_s * jitter[0], 0.15, 1.5),
        raise_s=raise_s,
        hold_s=hold,
        posture_s=_clip(skill.posture_s * jitter[3], 0.4, max(0.4, slack)),
        settle_s=_clip(skill.settle_s * jitter[4], 0.25, 1.5),
        end_dwell_s=_clip(skill.end_dwell_s * jitter[5], 0.1, 1.5),
        lower_s=_clip(skill.lower_s * jitter[6], 0.4, 1.5),
    )


def draw_orientation(skill: Skill, rng: np.random.Generator, habit: int = 1) -> int:
    """The side of a trial's first pass: the user's *habit* (±1), mirrored with probability ``switch_p``.

    One draw per trial, shared by both arms (one person: in the dual task the other hand mirrors it)."""
    return (1 if habit >= 0 else -1) * (-1 if rng.random() < skill.switch_p else 1)


def draw_path(skill: Skill, rng: np.random.Generator, orient: int = 1) -> PathIntent:
    """One arm's detour choices: margins (sometimes a long detour), S or one-sided, a graze, a hesitation,
    where to rejoin, overshoot, tremor; the first pass on side *orient* (:func:`draw_orientation`)."""
    margin = _pos(rng, skill.margin_m, skill.margin_sd_m, 0.03)
    margin_out = _pos(rng, margin, 0.4 * skill.margin_sd_m, 0.03)
    wide = bool(rng.random() < skill.wide_p)
    extra = float(rng.uniform(0.5, 1.5)) * skill.wide_m if wide else 0.0
    approach = _pos(rng, skill.approach_m, 0.35 * skill.approach_m + 0.005, -0.02)
    exit_ = _pos(rng, skill.approach_m, 0.35 * skill.approach_m + 0.005, -0.01)
    rejoin = _pos(rng, skill.rejoin_m, skill.rejoin_sd_m, 0.05)
    overshoot = np.abs(rng.normal(skill.overshoot, 0.5 * skill.overshoot + 1e-9, LEGS))
    pace = np.exp(rng.normal(0.0, skill.timing_sd, LEGS))
    freq = np.array([rng.uniform(0.5, 1.2), rng.uniform(1.5, 3.0), rng.uniform(8.0, 11.0)])
    amp = skill.tremor_m * _TREMOR_WEIGHTS * rng.uniform(0.7, 1.3, 3)
    phase = rng.uniform(0.0, 2.0 * math.pi, (3, 3))
    s_shape = bool(rng.random() < skill.s_shape_p)
    graze = int(rng.integers(0, 2)) if rng.random() < skill.graze_p else -1
    hesitate = float(rng.uniform(0.5, 1.5)) * skill.hesitate_s if rng.random() < skill.hesitate_p else 0.0
    return PathIntent(
        margin_in=margin + extra if graze != 0 else skill.graze_m,
        margin_out=margin_out + extra if graze != 1 else skill.graze_m,
        approach=approach,
        exit=exit_,
        rejoin=rejoin,
        offset=float(rng.normal(0.0, skill.offset_sd_m)),
        overshoot=overshoot,
        pace=pace,
        tremor_freq=freq,
        tremor_amp=amp,
        tremor_phase=phase,
        wide=wide,
        orient=1 if orient >= 0 else -1,
        s_shape=s_shape,
        graze=graze,
        hesitate_s=hesitate,
    )


# -- steering --------------------------------------------------------------------------------------


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 10s³ − 15s⁴ + 6s⁵ of normalised time, clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def _min_jerk_active(s: np.ndarray) -> np.ndarray:
    """:func:`min_jerk` of a float array, the same bits, evaluating the polynomial only where 0 < s < 1.

    Clipped to 0 the profile is exactly 0.0, clipped to 1 exactly 1.0 (1 · (10 + (−15 + 6)) in floats), so only
    the moving part needs the (costly) power; a sub-movement is moving for a small part of a trial. A NaN
    counts as moving, so it stays NaN as in :func:`min_jerk`."""
    profile = (s >= 1.0).astype(float)  # 1.0 after the sub-movement, 0.0 before it
    moving = ~((s <= 0.0) | profile.astype(bool))
    m = s[moving]
    profile[moving] = m**3 * (10.0 + m * (-15.0 + 6.0 * m))
    return profile


@dataclass(frozen=True)
class Steering:
    """The intended tool motion as a function of the time since the FSM took p_h0: superposed minimum-jerk
    sub-movements (after ``settle_s``) plus tremor. ``displacement(0) = 0``; the motion ends at
    ``start + Σ deltas``."""

    start: np.ndarray  # (2,) tool position when steering starts (the cut point)
    deltas: np.ndarray  # (K, 2) sub-movement displacements
    onsets: np.ndarray  # (K,) s after the settle
    durations: np.ndarray  # (K,)
    settle_s: float
    tremor_freq: np.ndarray
    tremor_amp: np.ndarray
    tremor_phase: np.ndarray  # (J, 3)
    vias: np.ndarray  # (V, 2) intended via points, the last one is the end

    @property
    def motion_s(self) -> float:
        """Duration of the motion itself (from the end of the settle)."""
        return float((self.onsets + self.durations).max())

    @property
    def end(self) -> np.ndarray:
        return self.start + self.deltas.sum(axis=0)

    def clean(self, tau: np.ndarray) -> np.ndarray:
        """(…, 2) displacement of the sub-movements alone at times *tau* since p_h0."""
        tau = np.asarray(tau, dtype=float)
        s = (tau[..., None] - self.settle_s - self.onsets) / self.durations
        return _min_jerk_active(s) @ self.deltas

    def tremor(self, tau: np.ndarray) -> np.ndarray:
        """(…, 3) tremor (robot x, y and the hand's height), zero at tau = 0."""
        return tremor(self.tremor_freq, self.tremor_amp, self.tremor_phase, tau)

    def displacement(self, tau: np.ndarray) -> np.ndarray:
        """(…, 2) intended tool displacement (sub-movements + tremor) at times *tau* since p_h0."""
        return self.clean(tau) + self.tremor(tau)[..., :2]


def tremor(freq: np.ndarray, amp: np.ndarray, phase: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(…, 3) sum of sinusoids per axis (robot x, y, the hand's height) at times *tau*, zero at tau = 0."""
    tau = np.asarray(tau, dtype=float)[..., None, None]
    wave = np.sin(2.0 * math.pi * freq[:, None] * tau + phase) - np.sin(phase)
    return (amp[:, None] * wave).sum(axis=-2)


def _planar_tremor(freq: np.ndarray, amp: np.ndarray, phase: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """(M, 2) :func:`tremor`'s robot x, y alone at the (M,) times *tau*, the same floats: the height is not
    computed, the times run along the arrays' last axis (long inner loops) and the sum over the sinusoids is
    written out (first + second + third, in the order the sum over their axis adds them)."""
    tau = np.asarray(tau, dtype=float).reshape(-1)
    planar = phase[:, :2, None]  # (J, 2, 1)
    wave = np.sin(2.0 * math.pi * freq[:, None, None] * tau + planar) - np.sin(phase)[:, :2, None]  # (J, 2, M)
    weighted = amp[:, None, None] * wave
    total = weighted[0]
    for j in range(1, len(freq)):
        total = total + weighted[j]
    return np.ascontiguousarray(total.T)


@dataclass(frozen=True)
class _ArmFrame:
    """An arm's fixed geometry, derived once from its :class:`ArmTask` (arrays read-only): the line's frame
    (:func:`line_frame`), its length, and where along it the bottles are."""

    origin: np.ndarray  # (2,) the line's start
    along: np.ndarray  # (2,) unit vector from start to end
    outward: dict[int, np.ndarray]  # side (±1) -> (2,) unit normal pointing to that side
    default_side: int  # the side a hand moved towards the camera moves the tool to
    origin_xy: tuple[float, float]  # the same vectors as Python floats
    along_xy: tuple[float, float]
    outward_xy: dict[int, tuple[float, float]]
    span: float  # the line's length (m)
    bottle_along: tuple[float, ...]  # each bottle's coordinate along the line (bottle_xy order)
    bottle_names: tuple[str, ...]  # :func:`bottle_names`


@dataclass(frozen=True)
class _ArmLine:
    """An arm's nominal line of *n* points (:meth:`ArmTask.line`, read-only) and each point's distance along it
    to the first bottle (:func:`_decision_index`)."""

    points: np.ndarray  # (n, 2)
    gap_to_first: np.ndarray  # (n,)


# Caches keyed by the ArmTask's id (an ArmTask holds a dict, so it is not hashable); each entry keeps its
# ArmTask, so the id is not reused while the entry lives, and is only used for that very object. An ArmTask is
# frozen; its bottles and camera rotation are taken as fixed, as ArmTask.bottle_xy already does.
_FRAMES: dict[int, tuple[ArmTask, _ArmFrame]] = {}
_LINES: dict[tuple[int, int], tuple[ArmTask, _ArmLine]] = {}
_CACHE_SIZE = 256  # entries per cache before it is emptied (tasks are few; this only bounds odd callers)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _arm_frame(arm_task: ArmTask) -> _ArmFrame:
    """The arm's :class:`_ArmFrame` (computed on first use, the same floats as computing it each time)."""
    entry = _FRAMES.get(id(arm_task))
    if entry is not None and entry[0] is arm_task:
        return entry[1]
    a0 = np.asarray(arm_task.start, dtype=float)
    u = np.subtract(arm_task.end, arm_task.start).astype(float)
    u /= np.linalg.norm(u)
    n = np.array([-u[1], u[0]])
    forward = (np.asarray(arm_task.camera_to_robot) @ np.array([0.0, 0.0, -1.0]))[:2]
    outward = {1: _readonly(n * 1.0), -1: _readonly(n * -1.0)}
    frame = _ArmFrame(
        origin=_readonly(a0),
        along=_readonly(u),
        outward=outward,
        default_side=1 if float(n @ forward) >= 0.0 else -1,
        origin_xy=(float(a0[0]), float(a0[1])),
        along_xy=(float(u[0]), float(u[1])),
        outward_xy={k: (float(v[0]), float(v[1])) for k, v in outward.items()},
        span=float(np.linalg.norm(np.subtract(arm_task.end, arm_task.start))),
        bottle_along=tuple(((arm_task.bottle_xy - a0) @ u).tolist()),
        bottle_names=tuple(_sorted_bottle_names(arm_task)),
    )
    if len(_FRAMES) >= _CACHE_SIZE:
        _FRAMES.clear()
    _FRAMES[id(arm_task)] = (arm_task, frame)
    return frame


def _arm_line(arm_task: ArmTask, n: int) -> _ArmLine:
    """The arm's :class:`_ArmLine` of *n* points (computed on first use)."""
    entry = _LINES.get((id(arm_task), n))
    if entry is not None and entry[0] is arm_task:
        return entry[1]
    points = arm_task.line(n)
    u = np.subtract(arm_task.end, arm_task.start)
    u = u / np.linalg.norm(u)
    line = _ArmLine(points=_readonly(points), gap_to_first=_readonly((arm_task.bottle_xy[0] - points) @ u))
    if len(_LINES) >= _CACHE_SIZE:
        _LINES.clear()
    _LINES[(id(arm_task), n)] = (arm_task, line)
    return line


def line_frame(arm_task: ArmTask, side: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, along unit, outward unit) of the arm's line; outward points to the detour side.

    By default the detour goes the way a hand moved towards the camera moves the tool (robot +x for arm 1,
    −x for arm 2: both hands push forward together in the dual task); *side* = ±1 picks the normal's sign.
    """
    frame = _arm_frame(arm_task)
    return frame.origin.copy(), frame.along.copy(), frame.outward[_side_sign(frame, side)].copy()


def _side_sign(frame: _ArmFrame, side: int | None) -> int:
    """±1: the sign of *side*, or the frame's default side for None."""
    pick = side if side is not None else frame.default_side
    return 1 if pick >= 0 else -1


def _maximum(a: float, b: float) -> float:
    """``np.maximum(a, b)`` of two floats: *a* unless *b* is larger (a NaN *a* wins, a NaN *b* too)."""
    return a if a >= b or a != a else b


def _minimum(a: float, b: float) -> float:
    """``np.minimum(a, b)`` of two floats: *a* unless *b* is smaller (a NaN *a* wins, a NaN *b* too)."""
    return a if a <= b or a != a else b


@dataclass(frozen=True)
class _Detour:
    """One arm's intended detour: the via points from the cut, the legs between them and the legs' own
    durations (before both hands are put in step by :func:`together`).

    A detour has at most five legs, so their numbers are Python floats: the same IEEE operations as numpy's
    elementwise ones on the arrays, without building an array for every step."""

    start: np.ndarray  # (2,) the tool at the cut
    vias: list[float]  # V via points, flat: x0, y0, x1, y1, …
    legs: list[tuple[float, float]]  # V legs: start -> first via, then via to via
    own_s: list[float]  # V: each leg's duration at this user's speed and pace


def _plan_detour(arm_task: ArmTask, start: np.ndarray, intent: PathIntent, skill: Skill, side: int | None) -> _Detour:
    """The via points of :func:`build_steering`'s detour and the legs' own durations."""
    frame = _arm_frame(arm_task)
    start = np.asarray(start, dtype=float)
    a_c = float((start - frame.origin) @ frame.along)
    span = frame.span
    ahead = [a for a in frame.bottle_along if a > a_c - 0.02]
    sign = float(intent.orient)
    if ahead:
        first, last = min(ahead), max(ahead)
        a_in = max(first - intent.approach, a_c + 0.02)
        if intent.s_shape and len(ahead) > 1:  # beside the first bottle, across between them, beside the last
            gap = last - first  # out beside the first bottle until CROSS of the gap, across, beside the last
            a_past = max(first + CROSS * gap, a_in + 0.02)
            a_before = max(last - CROSS * gap, a_past + 0.02)
            a_out = max(last + intent.exit, a_before + 0.02)
            a_end = min(a_out + intent.rejoin, max(span - 0.03, a_out + 0.03))
            coords = [
                (a_in, sign * intent.margin_in),
                (a_past, sign * intent.margin_in),
                (a_before, -sign * intent.margin_out),
                (a_out, -sign * intent.margin_out),
                (a_end, intent.offset),
            ]
        else:  # one sign for every bottle ahead
            a_out = max(last + intent.exit, a_in + 0.02)
            a_end = min(a_out + intent.rejoin, max(span - 0.03, a_out + 0.03))
            coords = [(a_in, sign * intent.margin_in), (a_out, sign * intent.margin_out), (a_end, intent.offset)]
    else:
        a_end = min(a_c + intent.rejoin, max(span - 0.03, a_c + 0.03))
        coords = [(0.5 * (a_c + a_end), 0.5 * sign * intent.margin_in), (a_end, intent.offset)]
    (ox, oy), (ux, uy), (nx, ny) = frame.origin_xy, frame.along_xy, frame.outward_xy[_side_sign(frame, side)]
    pace: list[float] = intent.pace.tolist()
    vias: list[float] = []
    legs: list[tuple[float, float]] = []
    own_s: list[float] = []
    px, py = start.tolist()
    for k, (a, b) in enumerate(coords):
        vx, vy = ox + a * ux + b * nx, oy + a * uy + b * ny  # origin + a u + b n
        lx, ly = vx - px, vy - py
        dist = math.sqrt(lx * lx + ly * ly)  # np.linalg.norm of the leg: sqrt of the sum of squares
        vias += (vx, vy)
        legs.append((lx, ly))
        own_s.append(_maximum(0.35, (0.25 + dist / skill.speed_mps) * pace[k]))
        px, py = vx, vy
    return _Detour(start, vias, legs, own_s)


def _steer(detour: _Detour, intent: PathIntent, skill: Skill, settle_s: float, legs_s: list[float]) -> Steering:
    """The sub-movements along *detour*'s legs taking *legs_s* each: overshoot, its correction after the
    latency, the blend between legs and a hesitation."""
    k = len(legs_s)
    onsets = [0.0]  # each leg starts when the previous one is within its blend of its end
    for d in legs_s[:-1]:
        onsets.append(onsets[-1] + (d - _minimum(skill.blend_s, 0.5 * d)))
    if intent.hesitate_s > 0.0 and k > 1:  # a pause before crossing (S) or before the last leg
        onsets[min(2, k - 1) :] = [t + intent.hesitate_s for t in onsets[min(2, k - 1) :]]
    overshoot: list[float] = intent.overshoot[:k].tolist()
    primary: list[float] = []  # each leg overshot by its fraction …
    correction: list[float] = []  # … and the overshoot taken back (flat x, y pairs)
    for (lx, ly), o in zip(detour.legs, overshoot, strict=True):
        grow = 1.0 + o
        primary += (lx * grow, ly * grow)
        correction += (-lx * o, -ly * o)
    return Steering(
        start=detour.start,
        deltas=np.array(primary + correction).reshape(-1, 2),
        onsets=np.array(onsets + [t + d + skill.latency_s for t, d in zip(onsets, legs_s, strict=True)]),
        durations=np.array(legs_s + [_maximum(0.3, 0.5 * d) for d in legs_s]),
        settle_s=settle_s,
        tremor_freq=intent.tremor_freq,
        tremor_amp=intent.tremor_amp,
        tremor_phase=intent.tremor_phase,
        vias=np.array(detour.vias).reshape(-1, 2),
    )


def build_steering(
    arm_task: ArmTask,
    start: np.ndarray,
    intent: PathIntent,
    skill: Skill,
    settle_s: float,
    side: int | None = None,
    legs_s: np.ndarray | None = None,
) -> Steering:
    """The detour from *start* (the tool at the cut) around the bottles still ahead, back to the line.

    *legs_s*: the primary sub-movements' durations, when both hands move together (:func:`together`)."""
    detour = _plan_detour(arm_task, start, intent, skill, side)
    if legs_s is not None and len(legs_s) == len(detour.legs):
        return _steer(detour, intent, skill, settle_s, np.asarray(legs_s, dtype=float).tolist())
    return _steer(detour, intent, skill, settle_s, detour.own_s)


def together(
    arms: list[ArmTask], starts: list[np.ndarray], intents: list[PathIntent], skill: Skill, settle_s: float
) -> list[Steering]:
    """Every arm's steering, both hands moving together: each sub-movement takes, for every arm, the longest
    of the arms' own durations for it (one person steers both tools in step, so their S's stay mirror images
    in time as well; the dual task). A single arm keeps its own timing."""
    detours = [_plan_detour(a, p, i, skill, None) for a, p, i in zip(arms, starts, intents, strict=True)]
    legs = [len(d.legs) for d in detours]
    if len(detours) < 2 or len(set(legs)) != 1:
        return [_steer(d, i, skill, settle_s, d.own_s) for d, i in zip(detours, intents, strict=True)]
    longest = [functools.reduce(_maximum, per_arm) for per_arm in zip(*(d.own_s for d in detours), strict=True)]
    return [_steer(d, i, skill, settle_s, longest) for d, i in zip(detours, intents, strict=True)]


# -- the intervention ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Intervention:
    """One arm's planned intervention. ``path`` is what the FSM records at ``rate_hz`` while following, from
    p_h0 at the end of the posture window (``path[0]`` = the cut point) to the recognised release gesture;
    ``clean`` the same without tremor and noise; ``t`` from p_h0."""

    arm: str
    decide: int  # index of the tool when the user decides
    trigger: int  # index of the tool when the right hand starts going up
    cut: int  # I_cut: the last executed point when the gesture is recognised
    timing: Timing
    timeline: Timeline  # on the trajectory's clock (point k is sent at k / rate_hz)
    steering: Steering
    t: np.ndarray  # (M,) s since p_h0
    path: np.ndarray  # (M, 2)
    clean: np.ndarray  # (M, 2)
    rate_hz: float

    @property
    def end(self) -> np.ndarray:
        """Where the intended detour ends (near the line past the last bottle)."""
        return self.steering.end


def _decision_index(line: _ArmLine, lead_m: float) -> int:
    """Index of the first point of the arm's *line* within *lead_m* (along the line) of the first bottle."""
    within = line.gap_to_first <= lead_m
    k = int(np.argmax(within))  # the first True (0 when there is none: checked below)
    return k if within[k] else len(within) - 1


def follow_samples(duration_s: float, rate_hz: float) -> np.ndarray:
    """Sample times 0, 1/rate, … covering *duration_s* (the FSM's ticks while following)."""
    return np.arange(math.ceil(duration_s * rate_hz) + 1) / rate_hz


def plan_task(
    task: Task,
    skill: Skill | str | float,
    rng: np.random.Generator,
    *,
    n_points: int | None = None,
    rate_hz: float | None = None,
    hold_s: float = HOLD_S,
    sides: dict[str, int] | None = None,
    habit: int = 1,
) -> dict[str, Intervention]:
    """One intervention per arm of *task*, with one shared decision, cut and release (one gesture for both).

    *habit*: the side (±1) this user passes the first bottle on, mirrored in a trial with probability
    ``skill.switch_p`` (:func:`draw_orientation`); *sides* flips an arm's outward normal (:func:`line_frame`)."""
    skill = as_skill(skill)
    n = n_points or task.n_points
    rate = rate_hz or task.rate_hz
    timing = draw_timing(skill, rng, hold_s)
    orient = draw_orientation(skill, rng, habit)
    intents = [draw_path(skill, rng, orient) for _ in task.arms]
    arm_lines = [_arm_line(a, n) for a in task.arms]
    decide = min(_decision_index(line, timing.lead_m) for line in arm_lines)
    t_trigger = decide / rate + timing.reaction_s
    trigger = min(math.floor(t_trigger * rate + 1e-9), n - 1)
    cut = min(math.floor((t_trigger + timing.detect_delay_s(hold_s)) * rate + 1e-9), n - 1)
    starts = [line.points[cut].copy() for line in arm_lines]  # the tool at the cut (a copy: lines are shared)
    sides = sides or {}
    if sides:
        steerings = [
            build_steering(a, p, intent, skill, timing.settle_s, sides.get(a.arm))
            for a, p, intent in zip(task.arms, starts, intents, strict=True)
        ]
    else:
        steerings = together(list(task.arms), starts, intents, skill, timing.settle_s)
    motion = max(s.motion_s for s in steerings)
    tl = timeline(timing, decide / rate, motion, hold_s)
    t = follow_samples(tl.release_start + timing.detect_delay_s(hold_s) - tl.follow, rate)
    out: dict[str, Intervention] = {}
    for a, steering in zip(task.arms, steerings, strict=True):
        moved = steering.clean(t)  # the sub-movements, shared by the clean and the recorded path
        clean = steering.start + moved
        noise = rng.normal(0.0, skill.noise_m, (len(t), 2))
        noise[0] = 0.0
        shake = _planar_tremor(steering.tremor_freq, steering.tremor_amp, steering.tremor_phase, t)
        path = steering.start + (moved + shake) + noise  # start + displacement(t) + noise, the same floats
        out[a.arm] = Intervention(a.arm, decide, trigger, cut, timing, tl, steering, t, path, clean, rate)
    return out


def plan_intervention(
    arm_task: ArmTask,
    skill: Skill | str | float,
    rng: np.random.Generator,
    n_points: int = 100,
    rate_hz: float = 10.0,
    *,
    hold_s: float = HOLD_S,
    side: int | None = None,
) -> Intervention:
    """One arm's intervention on its own (the single task, or one arm considered alone)."""
    task = Task("single", (arm_task,), n_points=n_points, rate_hz=rate_hz)
    sides = {arm_task.arm: side} if side is not None else None
    return plan_task(task, skill, rng, hold_s=hold_s, sides=sides)[arm_task.arm]


# -- the corrected sample --------------------------------------------------------------------------


def _norm_rows(v: np.ndarray, axis: int = -1) -> np.ndarray:
    """``np.linalg.norm(v, axis=axis)`` of a float array, the same floats (its own formula, without its checks)."""
    return np.sqrt(np.add.reduce(v * v, axis=axis))


def segment_distances(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(B,) smallest distance from each centre to the polyline through *points* (segments included)."""
    p = np.asarray(points, dtype=float)
    c = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(p) == 1:
        return _norm_rows(c - p[0], axis=1)
    return _segment_distances_xy(np.ascontiguousarray(p.T), c)


def _segment_distances_xy(xy: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """:func:`segment_distances` of a polyline of two or more points given as (2, N) coordinate rows, for (B, 2)
    centres. The same floats as summing products over a last axis of (x, y): each sum is x + y."""
    c = centres.T[:, :, None]  # (2, B, 1)
    a = xy[:, :-1]  # (2, S) segment starts
    ab = xy[:, 1:] - a  # (2, S) segment vectors
    sq = ab * ab
    ll = np.maximum(sq[0] + sq[1], 1e-18)
    rel = c - a[:, None, :]  # (2, B, S) each centre relative to each segment's start
    proj = rel * ab[:, None, :]
    s = np.minimum(np.maximum((proj[0] + proj[1]) / ll, 0.0), 1.0)  # np.clip(…, 0, 1), (B, S)
    d = c - (a[:, None, :] + s * ab[:, None, :])  # centre minus the segment's closest point
    dd = d * d
    return np.sqrt(dd[0] + dd[1]).min(axis=1)


def bottle_names(arm_task: ArmTask) -> list[str]:
    """The bottles' names in the order of :attr:`ArmTask.bottle_xy` (the order the line meets them)."""
    return list(_arm_frame(arm_task).bottle_names)


def _sorted_bottle_names(arm_task: ArmTask) -> list[str]:
    """:func:`bottle_names` computed from the task (cached per arm in its :class:`_ArmFrame`)."""
    names = list(arm_task.bottles)
    along = (np.array([arm_task.bottles[k] for k in names]) - np.asarray(arm_task.start)) @ np.subtract(
        arm_task.end, arm_task.start
    )
    return [names[i] for i in np.argsort(along)]


def path_length(points: np.ndarray) -> float:
    """Length of the polyline through *points* (m)."""
    return _path_length_xy(np.ascontiguousarray(np.asarray(points, dtype=float).T))


def _path_length_xy(xy: np.ndarray) -> float:
    """:func:`path_length` of a polyline given as (2, N) coordinate rows (the same floats)."""
    d = xy[:, 1:] - xy[:, :-1]
    dd = d * d
    return float(np.sqrt(dd[0] + dd[1]).sum())  # the segments' np.linalg.norm, then their (pairwise) sum


def connect_index(original: np.ndarray, point: np.ndarray, cut: int) -> int:
    """I_con of one arm: the original point after the cut nearest to *point* (:func:`wamrt.task.nearest_after`)."""
    return nearest_after(original, point, cut)[0]


@dataclass(frozen=True)
class CorrectedSample:
    """One arm's corrected trajectory: ``points`` = original[:cut+1] ++ modified ++ original[connect:]."""

    arm: str
    points: np.ndarray  # (N, 2)
    original: np.ndarray  # (n, 2)
    cut: int  # I_cut, the last executed original point
    connect: int  # I_con, the original point nearest to the modified segment's last point
    modified: np.ndarray  # (M, 2) the points recorded while following (after the cut point itself)
    clearance: np.ndarray  # (B,) smallest distance of the tool path from each bottle centre, line order
    knocked: tuple[str, ...]  # bottles whose centre the tool came within ``task.clearance`` of
    length: float  # tool path length (m)
    intervention: Intervention | None = None  # the plan it came from (None when recorded from a rollout)


def assemble(
    arm_task: ArmTask,
    original: np.ndarray,
    cut: int,
    recorded: np.ndarray,
    clearance: float,
    plan: Intervention | None = None,
    connect: int | None = None,
) -> CorrectedSample:
    """Algorithm 1's three segments from the points recorded while following (``recorded[0]`` = cut point);
    I_con is *connect* when given (the dual task's shared index), else this arm's own nearest point."""
    modified = np.asarray(recorded, dtype=float)[1:]
    last = modified[-1] if len(modified) else original[cut]
    con = connect_index(original, last, cut) if connect is None else connect
    points = np.concatenate([original[: cut + 1], modified, original[con:]])
    names = _arm_frame(arm_task).bottle_names
    xy = np.ascontiguousarray(points.T)  # (2, N), shared by the distances and the length
    dist = (
        _segment_distances_xy(xy, arm_task.bottle_xy)
        if len(points) > 1
        else segment_distances(points, arm_task.bottle_xy)
    )
    knocked = tuple(k for k, d in zip(names, dist, strict=True) if d < clearance)
    return CorrectedSample(arm_task.arm, points, original, cut, con, modified, dist, knocked, _path_length_xy(xy), plan)


def corrected_sample(
    task: Task, skill: Skill | str | float, rng: np.random.Generator, *, hold_s: float = HOLD_S, habit: int = 1
) -> dict[str, CorrectedSample]:
    """The trajectory Algorithm 1 produces per arm when the robot follows the hands instantly.

    Every arm reconnects at the FSM's one I_con (:func:`wamrt.task.shared_connect`, the rule
    :class:`~wamrt.intervention.fsm.InterventionFSM` applies): the index of the arm whose last guided point is
    closest to its own original trajectory."""
    plans = plan_task(task, skill, rng, hold_s=hold_s, habit=habit)
    lines = {a.arm: _arm_line(a, task.n_points).points.copy() for a in task.arms}  # each sample owns its copy
    nearest = {a.arm: nearest_after(lines[a.arm], plans[a.arm].path[-1], plans[a.arm].cut) for a in task.arms}
    con = shared_connect(nearest)
    out: dict[str, CorrectedSample] = {}
    for a in task.arms:
        plan = plans[a.arm]
        out[a.arm] = assemble(a, lines[a.arm], plan.cut, plan.path, task.clearance, plan, connect=con)
    return out
