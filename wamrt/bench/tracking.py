"""``wamrt bench tracking``: how closely the tool follows the single-arm task line, with and without the
controller's compliant terms (friction feed-forward + integral, docs/wam-model.md §9).

The driver's :class:`~wamrt.drivers.wam.controller.ArmController` (the fast law, as deployed) drives the
MuJoCo plant of the emulator (:class:`~wamrt.backends.emulator.mujoco_plant.MujocoScene`, the arm model's
Coulomb friction and viscous damping on every joint, no bottles) in SIMULATED time: a 2 ms control cycle
reads the joint angles, low-passes their finite difference as the loop does, computes the torques, and
they reach the joints one physics step (1 ms) later, as the loop's reply and write take part of its cycle.
The directional points are the task's line, (0.5, 0.4) → (0.5, −0.4) m at the task height, 100 points at
10 Hz, given with :meth:`~ArmController.set_point`. Deterministic: no wall clock, no threads; the same
run gives the same figures on any host (only the seconds it takes differ).

Errors [m], over the pass (from the first point until ``TAIL_S`` after the last), RMS and max:

* ``tracking``: the tool against the pose the controller commands, the tool position of its joint
  reference that cycle (3-D), and ``tracking_across``: that error's part across the task line;
* ``line``: the tool's distance from the commanded line segment (3-D), and ``lateral``: its horizontal
  distance across the line (robot x);
* ``reference_line`` / ``reference_lateral``: the same for the reference itself, the floor of the two
  above. The joint reference is eq. 1's attractor in joint space, chasing IK goals 8 mm apart: it lags
  ~0.45 s behind the points and so cuts the joint-space corners of the straight line (≈ 0.5 mm across it,
  as much in both runs); a torque law can only follow it more or less closely.

Printed and written as JSON with the host record; ``ratio`` is without / with (> 1: the terms help).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from wamrt.arm import kinematics
from wamrt.arm.models import Model
from wamrt.arm.params import SHOULDER_HEIGHT, TORQUE_LIMIT
from wamrt.backends.emulator.mujoco_model import single_arm_scene
from wamrt.backends.emulator.mujoco_plant import MujocoScene
from wamrt.drivers.wam import control
from wamrt.drivers.wam.controller import ArmController
from wamrt.errors import WamrtError
from wamrt.task import task

from .common import host_line, host_record, write_json

DT = 0.002  # the control period [s] (500 Hz)
PHYSICS_DT = 0.001  # the emulator's default MuJoCo timestep [s]
LATENCY_STEPS = 1  # physics steps between a cycle's sample and its torques reaching the joints
VELOCITY_OMEGA = 1000.0  # the loop's velocity low-pass [rad/s] (ControlLoop's velocity_omega default)
SETTLE_S = 0.5  # held at the line's start after activation, before the first point
TAIL_S = 1.0  # measured on after the last point (the arm arrives at the end)
SEED = np.array([0.0, 1.2, 0.0, 2.0, 0.0, -0.1, 0.0])  # near the task line: the IK's seed for its first point


@dataclass(frozen=True)
class Tracking:
    """One pass along the task line: errors [m] of the tool, and what the controller did."""

    law: str
    cycles: int
    tracking_rms: float
    tracking_max: float
    tracking_across_rms: float
    tracking_across_max: float
    line_rms: float
    line_max: float
    lateral_rms: float
    lateral_max: float
    reference_line_rms: float
    reference_lateral_rms: float
    max_abs_torque: list[float]  # per joint [N·m], over the whole run
    saturated_cycles: int  # cycles with any joint's torque clamped
    max_abs_integral: list[float]  # per joint [N·m]
    end_error: float  # tool to the line's end at the last cycle [m]


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of points ``(N, 3)`` from the segment a-b."""
    ab = b - a
    s = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.asarray(np.linalg.norm(p - (a + s[:, None] * ab), axis=1))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _ratio(without: float, with_ff: float) -> float:
    return without / with_ff if with_ff > 0 else math.inf


def _pairs() -> list[tuple[str, str]]:
    return [(FIGURES[i], FIGURES[i + 1]) for i in range(0, len(FIGURES), 2)]


def simulate(
    gains: control.Gains,
    *,
    law: str = "",
    points: int | None = None,
    model: Model = "wam7w",
) -> Tracking:
    """One deterministic pass of the arm along the single-arm task line under *gains* (the first *points*
    of the line's points, default all, at the task's rate), on a fresh MuJoCo plant."""
    t = task("single")
    line = t.arms[0].line(t.n_points)
    count = t.n_points if points is None else points
    if not 2 <= count <= t.n_points:
        raise WamrtError(f"the task line has {t.n_points} points: send 2 to {t.n_points}, not {count}")
    targets = np.column_stack([line[:count], np.full(count, t.height)])
    a, b = targets[0], targets[-1]  # the commanded line: from the first point sent to the last
    scene = MujocoScene(single_arm_scene(PHYSICS_DT, bottles=False, model=model))
    if not math.isclose(scene.model.opt.timestep, PHYSICS_DT):
        raise WamrtError("the scene's timestep is not the benchmark's")
    plant = scene.arms["arm1"]
    q0, ok = control.goal_from_point(targets[0], model, SEED)
    if not ok:
        raise WamrtError(f"the line's start {targets[0].tolist()} has no tool-down IK solution")
    plant.set_joint_positions(q0)
    plant.release_brakes()

    now = [0.0]

    def clock() -> float:
        return now[0]

    controller = ArmController(model, gains=gains, clock=clock, wall_clock=clock)
    every = round(1.0 / (t.rate_hz * DT))  # cycles between two points
    start = round(SETTLE_S / DT)
    cycles = start + (count - 1) * every + round(TAIL_S / DT)
    alpha = math.exp(-VELOCITY_OMEGA * DT)
    beta = (1.0 - alpha) / DT
    q_prev = plant.joint_positions()
    qd = np.zeros_like(q_prev)
    tool, ref_tool, integral_max = [], [], np.zeros(len(q0))
    torque_max = np.zeros(len(q0))
    saturated = 0
    tool_offset = np.array([0.0, 0.0, SHOULDER_HEIGHT])
    for k in range(cycles):
        now[0] = k * DT
        q = plant.joint_positions()
        qd = alpha * qd + beta * (q - q_prev)
        q_prev = q
        i = k - start
        if i >= 0 and i % every == 0 and i // every < count:
            report = controller.set_point(targets[i // every])
            if not report.accepted:
                raise WamrtError(f"the controller refused point {i // every}: {report.reason}")
        tau = controller.update(q, qd, DT, True)
        if i >= 0:  # the tool where the sample was taken, against the reference this cycle's PD aims at
            ref = controller.reference()
            assert ref is not None
            tool.append(plant.tool_position())
            ref_tool.append(kinematics.tool_position(ref, model) + tool_offset)
        scene.step(LATENCY_STEPS)  # the previous cycle's torques still act
        plant.set_joint_torques(tau)
        scene.step(round(DT / PHYSICS_DT) - LATENCY_STEPS)
        torque_max = np.maximum(torque_max, np.abs(tau))
        saturated += bool(controller.saturated.any())
        integral_max = np.maximum(integral_max, np.abs(controller.integral()))
    p, r = np.array(tool), np.array(ref_tool)
    across = np.array([-(b - a)[1], (b - a)[0], 0.0])
    across /= np.linalg.norm(across)
    tracking = np.linalg.norm(p - r, axis=1)
    tracking_across = np.abs((p - r) @ across)
    line_err = _segment_distance(p, a, b)
    lateral = np.abs((p - a) @ across)
    return Tracking(
        law=law,
        cycles=cycles,
        tracking_rms=_rms(tracking),
        tracking_max=float(tracking.max()),
        tracking_across_rms=_rms(tracking_across),
        tracking_across_max=float(tracking_across.max()),
        line_rms=_rms(line_err),
        line_max=float(line_err.max()),
        lateral_rms=_rms(lateral),
        lateral_max=float(lateral.max()),
        reference_line_rms=_rms(_segment_distance(r, a, b)),
        reference_lateral_rms=_rms((r - a) @ across),
        max_abs_torque=torque_max.tolist(),
        saturated_cycles=saturated,
        max_abs_integral=integral_max.tolist(),
        end_error=float(np.linalg.norm(p[-1] - b)),
    )


def compare(points: int | None = None, model: Model = "wam7w") -> tuple[Tracking, Tracking]:
    """The pass with the default gains (friction feed-forward + integral) and with the plain gravity + PD."""
    gains = control.Gains.for_model(model)
    with_ff = simulate(gains, law="feed-forward", points=points, model=model)
    without = simulate(gains.plain(), law="gravity + PD", points=points, model=model)
    return with_ff, without


FIGURES = (
    "tracking_rms",
    "tracking_max",
    "tracking_across_rms",
    "tracking_across_max",
    "line_rms",
    "line_max",
    "lateral_rms",
    "lateral_max",
)


def main(out: str = "bench/results/tracking.json", seconds: float | None = None, count: int | None = None) -> int:
    """*count*: directional points sent (the first of the line's 100; default all); *seconds*: the pass's
    length at the task's 10 Hz instead (``10·seconds`` points). Simulated time either way."""
    t = task("single")
    points = t.n_points if count is None else count
    if seconds is not None:
        points = min(points, round(seconds * t.rate_hz) + 1)
    if not 2 <= points <= t.n_points:
        raise WamrtError(f"bench tracking sends 2 to {t.n_points} points of the task line, not {points}")
    host = host_record()
    print(host_line(host))
    print(
        f"wamrt bench tracking: the tool along the single-arm task line ({points} points at {t.rate_hz:g} Hz,"
        f" {1 / DT:.0f} Hz control, MuJoCo plant with the model's friction, simulated time); errors in mm"
    )
    t0 = time.perf_counter()
    with_ff, without = compare(points)
    wall = time.perf_counter() - t0
    ratio = {f: _ratio(getattr(without, f), getattr(with_ff, f)) for f in FIGURES}
    head = ("tracking", "across", "line", "lateral")
    print(f"  {'':<16}" + " |".join(f" {h + ' rms':>12} {'max':>6}" for h in head))
    for r in (with_ff, without):
        print(
            f"  {r.law:<16}"
            + " |".join(f" {1e3 * getattr(r, f):12.3f} {1e3 * getattr(r, g):6.3f}" for f, g in _pairs())
        )
    print(f"  {'ratio w/o ÷ with':<16}" + " |".join(f" {ratio[f]:11.2f}x {ratio[g]:5.2f}x" for f, g in _pairs()))
    print(
        f"  the reference itself: line rms {1e3 * with_ff.reference_line_rms:.3f}, lateral rms"
        f" {1e3 * with_ff.reference_lateral_rms:.3f} (the attractor's own path, which the tool follows)"
    )
    peak = max(
        float(np.max(np.divide(r.max_abs_torque, TORQUE_LIMIT[: len(r.max_abs_torque)]))) for r in (with_ff, without)
    )
    print(
        f"  peak |τ| / torque limit {peak:.2f}, saturated cycles {with_ff.saturated_cycles} /"
        f" {without.saturated_cycles}; {with_ff.cycles + without.cycles} cycles in {wall:.1f} s wall clock"
    )
    gains = control.Gains.for_model("wam7w")
    doc: dict[str, Any] = {
        "benchmark": "tracking",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": host,
        "params": {
            "task": "single",
            "points": points,
            "rate_hz": t.rate_hz,
            "height_m": t.height,
            "control_dt_s": DT,
            "physics_dt_s": PHYSICS_DT,
            "latency_steps": LATENCY_STEPS,
            "velocity_omega": VELOCITY_OMEGA,
            "settle_s": SETTLE_S,
            "tail_s": TAIL_S,
            "gains": {
                "ki": gains.ki.tolist(),
                "integral_limit": gains.integral_limit.tolist(),
                "friction": gains.friction.tolist(),
                "viscous": gains.viscous.tolist(),
                "friction_scale": gains.friction_scale.tolist(),
                "v_eps": gains.v_eps,
            },
            "units": "m (errors), N·m (torques); simulated time",
        },
        "runs": [asdict(with_ff), asdict(without)],
        "ratio_without_over_with": ratio,
        "wall_s": wall,
    }
    print(f"wrote {write_json(doc, out)}")
    return 0
