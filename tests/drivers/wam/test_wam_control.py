"""The WAM driver's pure control functions (wamrt.drivers.wam.control) against docs/design.md §4-5 and
docs/wam-model.md §2."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wamrt.arm import kinematics as kin
from wamrt.arm.dynamics import ArmDynamics, ReferenceDynamics
from wamrt.arm.frames import base_to_robot, robot_to_base
from wamrt.arm.models import Model
from wamrt.arm.params import HOME, HOME_7G, JOINT_LOWER, JOINT_UPPER, SHOULDER_HEIGHT, TORQUE_LIMIT, arm_params
from wamrt.drivers.wam import control as ctl
from wamrt.drivers.wam.controller import ArmController, MoveRejected
from wamrt.task import TABLE_WORKSPACE, Workspace, clamp_to_workspace

DT = 0.002  # the driver's 2 ms cycle (docs/design.md §5)
TASK_Z = 0.15  # tool plate above the tabletop (docs/design.md §4)
READY = np.array([0.0, 1.2, 0.0, 2.0, 0.0, -0.1, 0.0])  # near the task line, inside the soft limits

angles = st.floats(-1.5, 1.5, allow_nan=False, allow_subnormal=False)
joint_vectors = st.lists(angles, min_size=7, max_size=7).map(np.array)


def run_attractor(p0, goal, steps, **kw):
    p, pd = np.asarray(p0, dtype=float), np.zeros(len(p0))
    ps, pds = [p], [pd]
    for _ in range(steps):
        p, pd = ctl.attractor_step(p, pd, goal, DT, **kw)
        ps.append(p)
        pds.append(pd)
    return np.array(ps), np.array(pds)


def task_line(n: int = 41) -> np.ndarray:
    y = np.linspace(-0.4, 0.4, n)
    return np.stack([np.full(n, 0.5), y, np.full(n, TASK_Z)], axis=-1)


# --------------------------------------------------------------------------------------------- gains


def test_gains_are_libbarretts_and_slice_to_4dof():
    g = ctl.Gains()
    assert g.n == 7
    np.testing.assert_array_equal(g.kp, [900, 2500, 600, 500, 50, 50, 8])
    np.testing.assert_array_equal(g.kd, [10, 20, 5, 2, 0.5, 0.5, 0.05])
    np.testing.assert_array_equal(g.limit, [25, 20, 15, 15, 5, 5, 5])
    g4 = ctl.Gains.for_model("wam4")
    assert g4.n == 4
    np.testing.assert_array_equal(g4.kp, g.kp[:4])
    np.testing.assert_array_equal(g4.limit, g.limit[:4])
    assert ctl.Gains.for_model("wam7g").n == 7
    with pytest.raises(ValueError):
        g.kp[0] = 1.0  # read-only
    with pytest.raises(ValueError):
        ctl.Gains(kp=[1, 2], kd=[1], limit=[1, 2])


def test_gains_carry_the_compliant_terms_with_their_defaults():
    g = ctl.Gains()
    assert g.friction_on and g.integral_on  # on by default
    np.testing.assert_array_equal(g.ki, 2.0 * g.kp)
    np.testing.assert_array_equal(g.integral_limit, [2.5, 4, 1.5, 1.5, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(g.friction, arm_params("wam7w").friction)
    np.testing.assert_array_equal(g.viscous, arm_params("wam7w").damping)
    np.testing.assert_array_equal(g.friction_scale, 1.0)
    assert g.v_eps == ctl.FRICTION_V_EPS == 0.02
    np.testing.assert_array_equal(g.coulomb_ff, g.friction)
    np.testing.assert_array_equal(g.ki_used, g.ki)
    assert np.all(g.integral_limit < 0.25 * TORQUE_LIMIT)  # well below the torque limits
    g4 = ctl.Gains.for_model("wam4", friction_scale=0.5)
    np.testing.assert_array_equal(g4.coulomb_ff, 0.5 * arm_params("wam4").friction)
    np.testing.assert_array_equal(g4.integral_limit, g.integral_limit[:4])
    plain = g.plain()
    assert not plain.friction_on and not plain.integral_on
    np.testing.assert_array_equal(plain.coulomb_ff, 0.0)
    np.testing.assert_array_equal(plain.viscous_ff, 0.0)
    np.testing.assert_array_equal(plain.ki_used, 0.0)
    np.testing.assert_array_equal(plain.ki, g.ki)  # the gains stay, only the terms are off
    law = g.law_floats()
    assert law.ki == g.ki.tolist() and law.torque_limit == TORQUE_LIMIT.tolist() and law.v_eps == g.v_eps


# ---------------------------------------------------------------------------------- velocity filter


@pytest.mark.parametrize("dt", [0.0005, DT, 0.02, 1.0])
def test_velocity_filter_converges_on_a_ramp(dt):
    vel = np.array([0.3, -1.0, 0.0, 2.0, 0.5, -0.5, 5.0])
    f = ctl.VelocityFilter.start(np.zeros(7))
    for k in range(1, 400):
        f = f.update(vel * k * dt, dt)
    np.testing.assert_allclose(f.v, vel, atol=1e-9)


def test_velocity_filter_is_a_first_order_lag():
    # 180 rad/s: a velocity step reaches 1 − e⁻¹ of its value after 1/ω (libbarrett joint_velocity_filter)
    v, prev = 0.0, 0.0
    steps = round((1 / ctl.VELOCITY_FILTER_OMEGA) / 1e-5)
    for k in range(1, steps + 1):
        v = float(ctl.filter_velocity(prev, k * 1e-5, v, 1e-5)[()])
        prev = k * 1e-5
    assert v == pytest.approx(1 - math.exp(-1), rel=1e-2)
    with pytest.raises(ValueError):
        ctl.filter_velocity(0.0, 1.0, 0.0, 0.0)


@given(
    dt=st.floats(1e-5, 10.0),
    omega=st.floats(1.0, 1e3),
    v0=st.floats(-10, 10),
    dq=st.floats(-1, 1),
)
def test_velocity_filter_output_between_previous_and_raw(dt, omega, v0, dq):
    v = float(ctl.filter_velocity(0.0, dq, v0, dt, omega))
    raw = dq / dt
    assert min(v0, raw) - 1e-9 * (1 + abs(raw)) <= v <= max(v0, raw) + 1e-9 * (1 + abs(raw))


# --------------------------------------------------------------------------------------- attractor


def test_attractor_converges_without_overshoot():
    p0 = READY
    goal = READY + np.array([0.3, -0.2, 0.1, 0.4, -0.05, 0.2, -0.3])
    ps, pds = run_attractor(p0, goal, 5000)  # 10 s = 50 time constants
    np.testing.assert_allclose(ps[-1], goal, atol=1e-9)
    err = (ps - goal) * np.sign(p0 - goal)  # ≥ 0 all the way: never past the goal
    assert err.min() >= 0.0
    assert np.all(np.diff(err, axis=0) <= 1e-15)  # monotonic approach
    assert np.abs(pds).max() <= ctl.ATTRACTOR_VMAX


def test_attractor_respects_the_velocity_limit_and_still_does_not_overshoot():
    goal = READY + np.array([1.0, -0.8, 1.5, 0.9, -1.5, 1.0, 1.5])
    vmax = np.array([1.0, 0.5, 1.0, 0.8, 2.0, 2.0, 0.3])
    ps, pds = run_attractor(READY, goal, 8000, vmax=vmax)
    assert np.all(np.abs(pds) <= vmax)
    assert np.all(np.abs(np.diff(ps, axis=0)) <= vmax * DT + 1e-15)
    assert np.isclose(np.abs(pds[:, 0]).max(), 1.0)  # the limit is reached (the clip is active)
    np.testing.assert_allclose(ps[-1], goal, atol=1e-6)
    assert ((ps - goal) * np.sign(READY - goal)).min() >= 0.0
    _, pds_free = run_attractor(READY, goal, 8000, vmax=vmax, amax=None)
    assert np.diff(np.abs(pds), axis=0).max() <= ctl.ATTRACTOR_AMAX * DT + 1e-12  # speeds up at ≤ amax
    assert np.abs(np.diff(pds, axis=0)).max() <= 1.05 * ctl.ATTRACTOR_AMAX * DT  # the last step may brake more
    assert np.abs(np.diff(pds_free, axis=0)).max() > 10 * ctl.ATTRACTOR_AMAX * DT  # eq. 1 alone is not


def test_attractor_without_acceleration_limit_never_overshoots():
    goal = READY + np.array([1.0, -0.8, 1.5, 0.9, -1.5, 1.0, 1.5])
    ps, _ = run_attractor(READY, goal, 8000, vmax=np.array([1.0, 0.5, 1.0, 0.8, 2.0, 2.0, 0.3]), amax=None)
    assert ((ps - goal) * np.sign(READY - goal)).min() >= 0.0


def test_goal_jump_gives_no_reference_jump():
    p, pd = run_attractor(READY, READY + 0.1, 300)
    p, pd = p[-1], pd[-1]
    for goal in (READY - 2.0, READY + 2.0, np.full(7, 1e6)):
        p2, pd2 = ctl.attractor_step(p, pd, goal, DT)
        assert np.all(np.abs(p2 - p) <= ctl.ATTRACTOR_VMAX * DT + 1e-15)
        assert np.all(np.abs(pd2) <= ctl.ATTRACTOR_VMAX)


def test_attractor_stays_in_the_soft_limits_and_never_jumps_into_them():
    lo, hi = ctl.soft_limits("wam7w")
    np.testing.assert_allclose(lo, JOINT_LOWER + math.radians(5))
    np.testing.assert_allclose(hi, JOINT_UPPER - math.radians(5))
    ps, pds = run_attractor(READY, JOINT_UPPER + 1.0, 6000)
    np.testing.assert_allclose(ps[-1], hi)
    assert np.all(ps <= hi + 1e-12)
    np.testing.assert_array_equal(pds[-1], 0.0)  # held at the limit, not pushing
    # home is folded against the J2/J4 stops, outside the soft limits: the reference must not jump there
    ps, _ = run_attractor(HOME, READY, 6000)
    assert np.all(np.abs(np.diff(ps, axis=0)) <= ctl.ATTRACTOR_VMAX * DT + 1e-15)
    np.testing.assert_allclose(ps[-1], READY, atol=1e-6)
    # and from home a goal further out cannot push it further out
    p, _ = ctl.attractor_step(HOME, np.zeros(7), HOME + np.array([0, -1, 0, 1, 0, 0, 0]), DT)
    assert p[1] == HOME[1] and p[3] == HOME[3]


def test_attractor_4dof_defaults_and_explicit_gains():
    p, pd = ctl.attractor_step(READY[:4], np.zeros(4), READY[:4] + 0.1, DT)
    assert p.shape == pd.shape == (4,)
    ps, _ = run_attractor(READY[:4], READY[:4] + 0.2, 3000, kp=100.0, kd=20.0, limits=(-np.inf, np.inf))
    np.testing.assert_allclose(ps[-1], READY[:4] + 0.2, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(start=joint_vectors, goal=joint_vectors, kp=st.floats(1.0, 400.0), vmax=st.floats(0.05, 3.0))
def test_attractor_properties(start, goal, kp, vmax):
    lo, hi = ctl.soft_limits()
    start = np.clip(start, lo, hi)
    p, pd = start, np.zeros(7)
    for _ in range(200):
        p2, pd2 = ctl.attractor_step(p, pd, goal, DT, kp, vmax=vmax)
        assert np.all(np.abs(p2 - p) <= vmax * DT * (1 + 1e-12))
        assert np.all(np.abs(pd2) <= vmax)
        assert np.all((p2 >= lo) & (p2 <= hi))
        target = np.clip(goal, lo, hi)
        assert np.all((p2 - target) * np.sign(start - target) >= -1e-12)  # never past the goal
        p, pd = p2, pd2


# ------------------------------------------------------------------------------------------ torques


def test_pd_clamp_applies_to_pd_only():
    g = ctl.Gains()
    q = READY
    gravity = kin.gravity_torques(q)
    # no error: gravity passes through unclamped
    tau, sat = ctl.joint_torques(q, np.zeros(7), q, np.zeros(7), g, gravity)
    np.testing.assert_allclose(tau, gravity)
    assert not sat.any()
    # J2 gravity 26 N·m exceeds the 20 N·m PD clamp but is inside TORQUE_LIMIT's 30 N·m
    grav = np.array([0.0, -26.0, 0, 0, 0, 0, 0])
    tau, sat = ctl.joint_torques(q, np.zeros(7), q, np.zeros(7), g, grav)
    assert tau[1] == -26.0 and not sat.any()
    # a big position error saturates the PD at control_signal_limit, on top of gravity
    tau, sat = ctl.joint_torques(q, np.zeros(7), q + 1.0, np.zeros(7), g, grav)
    np.testing.assert_allclose(tau, g.limit + grav)
    assert sat.all()
    # velocity error counts in the PD
    tau, sat = ctl.joint_torques(q, np.ones(7), q, np.zeros(7), g, np.zeros(7))
    np.testing.assert_allclose(tau, -g.kd)
    assert not sat.any()


def test_total_is_clamped_to_torque_limit():
    g = ctl.Gains()
    grav = np.array([10.0, 25.0, 1.0, 4.0, 1.0, -1.0, 0.5])
    tau, sat = ctl.joint_torques(READY, np.zeros(7), READY + 1.0, np.zeros(7), g, grav)
    np.testing.assert_allclose(tau, np.minimum(g.limit + grav, TORQUE_LIMIT))
    np.testing.assert_array_equal(sat, True)
    assert np.all(np.abs(tau) <= TORQUE_LIMIT)
    tau, _ = ctl.joint_torques(READY, np.zeros(7), READY - 1.0, np.zeros(7), g, -grav, torque_limit=1.0)
    np.testing.assert_allclose(tau, -1.0)


def test_joint_torques_batched_and_4dof():
    g4 = ctl.Gains.for_model("wam4")
    q = np.zeros((5, 4))
    tau, sat = ctl.joint_torques(q, q, q + 0.005, q, g4, kin.gravity_torques(q, "wam4"))
    assert tau.shape == sat.shape == (5, 4)
    assert not sat.any()
    np.testing.assert_allclose(tau, 0.005 * g4.kp + kin.gravity_torques(q, "wam4"))


LAWS = {  # the compliant terms on and off: every combination is a law the driver may run
    "both": ctl.Gains(),
    "plain": ctl.Gains().plain(),
    "friction": ctl.Gains(integral_on=False),
    "integral": ctl.Gains(friction_on=False),
    "tuned": ctl.Gains(friction_scale=[1.5, 0.5, 1, 0, 2, 1, 1], ki=ctl.Gains().kp, v_eps=0.1),
}
fractions = st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7).map(np.array)


@settings(max_examples=100)
@given(
    err=joint_vectors,
    derr=joint_vectors,
    grav=st.lists(st.floats(-40, 40), min_size=7, max_size=7),
    law=st.sampled_from(sorted(LAWS)),
    integral=fractions,
)
def test_joint_torques_bounds(err, derr, grav, law, integral):
    g = LAWS[law]
    grav = np.array(grav)
    acc = integral * g.integral_limit
    tau, sat = ctl.joint_torques(np.zeros(7), np.zeros(7), err, derr, g, grav, integral=acc)
    assert np.all(np.abs(tau) <= TORQUE_LIMIT)
    pd = g.kp * err + g.kd * derr
    pd_c = np.clip(pd, -g.limit, g.limit)
    ff = g.coulomb_ff * np.tanh(derr / g.v_eps) + g.viscous_ff * derr  # q̇_ref = derr, q̇ = 0
    np.testing.assert_allclose(tau, np.clip(grav + pd_c + ff + acc, -TORQUE_LIMIT, TORQUE_LIMIT))
    np.testing.assert_array_equal(sat, (np.abs(pd) > g.limit) | (np.abs(grav + pd_c + ff + acc) > TORQUE_LIMIT))
    if law == "plain":  # the terms off (and no integral, as the controller keeps it): gravity + PD, bit for bit
        plain, _ = ctl.joint_torques(np.zeros(7), np.zeros(7), err, derr, g, grav)
        np.testing.assert_array_equal(plain, np.clip(grav + pd_c, -TORQUE_LIMIT, TORQUE_LIMIT))


# ---------------------------------------------------------------------------------------- workspace


def test_workspace_clamp_clamps_and_flags():
    inside = np.array([0.5, 0.1, TASK_Z])
    p, flag = clamp_to_workspace(inside)
    np.testing.assert_array_equal(p, inside)
    assert not flag
    pts = np.array([[1.2, 0.0, TASK_Z], [0.5, -0.9, TASK_Z], [0.5, 0.0, -0.1], [0.0, 2.0, 3.0], inside])
    p, flag = clamp_to_workspace(pts)
    np.testing.assert_allclose(p[:4], [[0.85, 0, TASK_Z], [0.5, -0.6, TASK_Z], [0.5, 0, 0.05], [0.25, 0.6, 0.5]])
    np.testing.assert_array_equal(flag, [True, True, True, True, False])
    ws = Workspace(x=(0.4, 0.6), y=(-0.1, 0.1), z=(0.1, 0.2))
    p, flag = clamp_to_workspace([0.5, 0.5, 0.5], ws)
    np.testing.assert_allclose(p, [0.5, 0.1, 0.2])
    assert flag
    with pytest.raises(ValueError):
        Workspace(x=(1.0, 0.0))


def test_robot_and_base_frames():
    p = np.array([0.5, 0.2, TASK_Z])
    np.testing.assert_allclose(robot_to_base(p), [0.5, 0.2, TASK_Z - SHOULDER_HEIGHT])
    np.testing.assert_allclose(base_to_robot(robot_to_base(p)), p)


@given(st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_workspace_clamp_properties(point):
    p, flag = clamp_to_workspace(point)
    ws = TABLE_WORKSPACE
    assert np.all((p >= ws.lower) & (p <= ws.upper))
    assert bool(flag) == (not np.array_equal(p, point))
    p2, flag2 = clamp_to_workspace(p)
    np.testing.assert_array_equal(p2, p)
    assert not flag2


# ------------------------------------------------------------------------------------------- goals


def test_goal_from_point_on_the_task_line():
    pts = task_line()
    goals, ok = ctl.goal_from_point(pts, "wam7w", READY)
    assert ok.all()
    tool = kin.fk(goals)
    np.testing.assert_allclose(base_to_robot(tool[..., :3, 3]), pts, atol=1e-6)
    np.testing.assert_allclose(tool[..., :3, 2], np.broadcast_to(kin.DOWN, pts.shape), atol=1e-9)
    assert kin.within_limits(goals).all()
    for p in pts[::10]:  # one point at a time, as the driver does
        q, ok1 = ctl.goal_from_point(p, "wam7w", READY)
        assert ok1
        np.testing.assert_allclose(base_to_robot(kin.tool_position(q)), p, atol=1e-6)


def test_goal_from_point_clamps_first():
    q, ok = ctl.goal_from_point([0.5, -0.2, -0.3], "wam7w", READY)  # below the table
    assert ok
    np.testing.assert_allclose(base_to_robot(kin.tool_position(q)), [0.5, -0.2, 0.05], atol=1e-6)


def test_goal_from_point_keeps_yaw_and_the_current_goal_on_failure():
    q_now = READY.copy()
    q_now[6] = 0.7
    q, ok = ctl.goal_from_point([0.5, 0.1, TASK_Z], "wam7w", q_now)
    assert ok and q[6] == pytest.approx(0.7)
    q, ok = ctl.goal_from_point([0.5, 0.1, TASK_Z], "wam7w", q_now, yaw=-0.3)
    assert ok and q[6] == pytest.approx(-0.3)
    # the far corner of the box is out of tool-down reach: the goal is kept
    goal = READY + 0.05
    q, ok = ctl.goal_from_point([0.85, 0.6, 0.05], "wam7w", READY, goal)
    assert not ok
    np.testing.assert_array_equal(q, goal)
    q, ok = ctl.goal_from_point([np.nan, 0.0, TASK_Z], "wam7w", READY)
    assert not ok
    np.testing.assert_array_equal(q, READY)
    with pytest.raises(ValueError):
        ctl.goal_from_point([0.5, 0.0, TASK_Z], "wam4", READY[:4])


# ------------------------------------------------------------------------------------------ profile


def check_profile(q0, q1, vmax, amax, n=2001):
    prof = ctl.trapezoid(q0, q1, vmax, amax)
    t = np.linspace(-0.5, prof.duration + 0.5, n)
    q, qd = ctl.sample(prof, t)
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    np.testing.assert_allclose(ctl.sample(prof, 0.0)[0], q0, atol=1e-12)
    np.testing.assert_allclose(ctl.sample(prof, prof.duration)[0], q1, atol=1e-12)
    np.testing.assert_array_equal(q[t <= 0], np.broadcast_to(q0, q[t <= 0].shape))
    np.testing.assert_array_equal(q[t >= prof.duration], np.broadcast_to(q1, q[t >= prof.duration].shape))
    np.testing.assert_array_equal(qd[(t <= 0) | (t >= prof.duration)], 0.0)
    sign = np.sign(q1 - q0)
    assert np.all(np.diff(q, axis=0) * sign >= -1e-12)  # monotonic per joint
    assert np.all(qd * sign >= 0)
    assert np.all(np.abs(qd) <= np.asarray(vmax) * (1 + 1e-9))
    acc = np.diff(qd, axis=0) / np.diff(t)[:, None]
    assert np.all(np.abs(acc) <= np.asarray(amax) * (1 + 1e-6) + 1e-9)
    # synchronised: s(t) is the same for every moving joint
    moving = q1 != q0
    if moving.any():
        s = (q[:, moving] - q0[moving]) / (q1 - q0)[moving]
        np.testing.assert_allclose(s, np.broadcast_to(s[:, :1], s.shape), atol=1e-9)
    if prof.duration < 1e-3:  # (hypothesis finds 1e-49 rad moves: no useful finite differences there)
        return prof, qd
    # velocity is the derivative of position
    tm = np.linspace(0.0, prof.duration, 4001)
    qm, qdm = ctl.sample(prof, tm)
    np.testing.assert_allclose(np.gradient(qm, tm, axis=0)[1:-1], qdm[1:-1], atol=2e-3 * max(1, prof.duration))
    return prof, qd


def test_trapezoid_long_move_has_a_flat_phase_at_vmax():
    q1 = np.array([1.0, 3.2, 0.0, -1.1, 0.2, 0.4, 0.0])
    prof, qd = check_profile(HOME, HOME + q1, ctl.MOVE_VMAX, ctl.MOVE_AMAX)
    assert prof.t_flat > 0
    # J2 (the longest move) limits it: peak 0.5 rad/s, duration = d/v + v/a
    assert np.abs(qd[:, 1]).max() == pytest.approx(0.5)
    assert prof.duration == pytest.approx(3.2 / 0.5 + 0.5 / 0.5)


def test_trapezoid_short_move_is_triangular():
    q0 = np.zeros(7)
    q1 = np.array([0.1, -0.05, 0.0, 0.0, 0.0, 0.0, 0.02])
    prof, qd = check_profile(q0, q1, 0.5, 0.5)
    assert prof.t_flat == 0
    assert prof.duration == pytest.approx(2 * math.sqrt(0.1 / 0.5))
    assert np.abs(qd[:, 0]).max() < 0.5


def test_trapezoid_per_joint_limits_and_zero_move():
    q1 = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    prof, qd = check_profile(np.zeros(7), q1, np.array([0.5, 0.1, 1, 1, 1, 1, 1]), 2.0)
    assert np.abs(qd[:, 1]).max() == pytest.approx(0.1)
    prof = ctl.trapezoid(HOME, HOME)
    assert prof.duration == 0.0
    q, qd = ctl.sample(prof, [0.0, 1.0])
    np.testing.assert_array_equal(q, [HOME, HOME])
    np.testing.assert_array_equal(qd, 0.0)
    with pytest.raises(ValueError):
        ctl.trapezoid(np.zeros(7), q1, vmax=0.0)


@settings(max_examples=40, deadline=None)
@given(
    q0=joint_vectors,
    q1=joint_vectors,
    vmax=st.floats(0.05, 3.0),
    amax=st.floats(0.05, 5.0),
)
def test_trapezoid_properties(q0, q1, vmax, amax):
    check_profile(q0, q1, vmax, amax, n=801)


# ---------------------------------------------------------------------------------------- staleness


def test_target_fresh():
    assert ctl.target_fresh(10.0, 10.2, 0.5)
    assert ctl.target_fresh(10.0, 10.5, 0.5)
    assert not ctl.target_fresh(10.0, 10.6, 0.5)
    assert not ctl.target_fresh(None, 10.0, 0.5)
    assert not ctl.target_fresh(float("nan"), 10.0, 0.5)
    assert not ctl.target_fresh(20.0, 10.0, 0.5)  # far in the future: a clock mix-up
    assert ctl.target_fresh(10.1, 10.0, 0.5)


@given(stamp=st.floats(0, 1e6), age=st.floats(0, 10), timeout=st.floats(0.01, 5))
def test_target_fresh_property(stamp, age, timeout):
    assert ctl.target_fresh(stamp, stamp + age, timeout) == ((stamp + age) - stamp <= timeout)


# ------------------------------------------------------------------- the float forms of the control law


@settings(max_examples=300)
@given(
    p=joint_vectors,
    pd=st.lists(st.floats(-1.5, 1.5), min_size=7, max_size=7),
    goal=st.lists(st.floats(-4.0, 4.0), min_size=7, max_size=7),
    dt=st.floats(1e-3, 4e-3),
    kp=st.floats(1.0, 200.0),
    vmax=st.floats(0.05, 3.0),
    amax=st.one_of(st.none(), st.floats(0.1, 10.0)),
    outside=st.booleans(),
)
def test_attractor_step_floats_is_attractor_step(p, pd, goal, dt, kp, vmax, amax, outside):
    lo, hi = ctl.soft_limits()
    if outside:  # a reference outside the soft limits (activation at home) may only move back in
        p = p * 1.5
    ref = ctl.attractor_step(p, pd, goal, dt, kp, vmax=vmax, amax=amax, limits=(lo, hi))
    got = ctl.attractor_step_floats(p.tolist(), pd, goal, dt, kp, vmax, amax, lo.tolist(), hi.tolist())
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-12)


@settings(max_examples=300)
@given(
    err=st.lists(st.floats(-0.1, 0.1), min_size=7, max_size=7),
    derr=st.lists(st.floats(-3, 3), min_size=7, max_size=7),
    grav=st.lists(st.floats(-40, 40), min_size=7, max_size=7),
    ref_speed=st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7),
    integral=fractions,
    law=st.sampled_from(sorted(LAWS)),
    dt=st.one_of(st.floats(1e-3, 4e-3), st.just(0.2)),  # 0.2: a stall, integrated for INTEGRAL_DT_MAX only
)
def test_joint_torques_floats_is_joint_torques(err, derr, grav, ref_speed, integral, law, dt):
    """The float law's torques, saturation flags and new integral are the numpy law's (joint_torques, then
    integral_step), for every combination of the compliant terms."""
    g = LAWS[law]
    q, qd_ref = READY, np.array(ref_speed)  # the reference's speed sets the friction feed-forward
    q_ref, qd = READY + np.array(err), qd_ref - np.array(derr)
    acc = integral * 1.2 * g.integral_limit  # at times beyond the clamp: the step clamps it
    tau, sat = ctl.joint_torques(q, qd, q_ref, qd_ref, g, grav, integral=acc)
    new = ctl.integral_step(acc, q_ref, q, sat, g, dt)
    got_tau, got_sat, got_new = ctl.joint_torques_floats(
        q.tolist(), qd.tolist(), q_ref.tolist(), qd_ref.tolist(), grav, g.law_floats(), acc.tolist(), dt
    )
    np.testing.assert_allclose(got_tau, tau, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got_sat, sat)
    np.testing.assert_allclose(got_new, new, rtol=0, atol=1e-12)
    assert isinstance(got_new, list) and all(isinstance(x, float) for x in got_new)
    kept = np.clip(acc, -g.integral_limit, g.integral_limit)
    np.testing.assert_array_equal(new[sat], kept[sat])  # saturated: kept as it was (anti-windup), in its clamp
    free = ~sat
    want = np.clip(acc + g.ki_used * (q_ref - q) * ctl.integral_dt(dt), -g.integral_limit, g.integral_limit)
    np.testing.assert_allclose(new[free], want[free], rtol=0, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(q0=joint_vectors, q1=joint_vectors, vmax=st.floats(0.05, 3.0), amax=st.floats(0.05, 5.0))
def test_sample_floats_is_sample(q0, q1, vmax, amax):
    prof = ctl.trapezoid(q0, q1, vmax, amax)
    for t in (-0.1, 0.0, 0.3 * prof.t_acc, prof.t_acc, 0.5 * prof.duration, prof.duration - 1e-4, prof.duration, 99.0):
        q, qd = ctl.sample(prof, t)
        got_q, got_qd = ctl.sample_floats(prof, t)
        np.testing.assert_allclose(got_q, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_qd, qd, rtol=0, atol=1e-12)


def test_elbow_speed_scale_step_and_max_abs_difference():
    rng = np.random.default_rng(2)
    for _ in range(100):
        a, b = rng.normal(size=6), rng.normal(size=6)
        speed = max(np.linalg.norm(b[:3] - a[:3]), np.linalg.norm(b[3:] - a[3:])) / DT
        assert ctl.elbow_speed(a.tolist(), b.tolist(), DT) == pytest.approx(speed, rel=1e-14)
        prev, ref, ref_d, s = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7), rng.uniform()
        got = ctl.scale_step(prev.tolist(), ref.tolist(), ref_d.tolist(), s)
        np.testing.assert_array_equal(got[0], prev + s * (ref - prev))
        np.testing.assert_array_equal(got[1], s * ref_d)
        assert ctl.max_abs_difference(prev.tolist(), ref.tolist()) == np.abs(prev - ref).max()
    assert ctl.max_abs_difference([], []) == 0.0


@pytest.mark.parametrize("model", ["wam7w", "wam4"])
def test_elbow_step_bound_bounds_the_elbow_points_step(model):
    p = arm_params(model)
    levers = ctl.elbow_levers(p.dh.tolist(), 0.35)
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(3000):
        a = rng.uniform(p.lower, p.upper)
        b = a + rng.normal(0.0, 10.0 ** rng.uniform(-4, -0.5), p.n)
        (e0, b0), (e1, b1) = kin.elbow_points(a), kin.elbow_points(b)
        moved = max(np.linalg.norm(e1 - e0), np.linalg.norm(b1 - b0))
        worst = max(worst, moved / ctl.elbow_step_bound(a.tolist(), b.tolist(), levers))
    assert 0.5 < worst <= 1.0  # a bound, and not a useless one


# ----------------------------------------------- the controller: fast law against the numpy reference


@dataclass
class FakeClock:
    t: float = 100.0

    def __call__(self) -> float:
        return self.t


@dataclass
class Twins:
    """Controllers of one model driven through the same updates: the numpy reference first, then the fast
    law on MuJoCo (the default) and, with *numpy_law*, on the numpy dynamics; every result must match."""

    model: Model
    numpy_law: bool = True
    clock: FakeClock = field(default_factory=FakeClock)
    tol: float = 1e-9
    workspace: Workspace = TABLE_WORKSPACE
    gains: ctl.Gains | None = None  # default: the model's, every compliant term on

    def __post_init__(self) -> None:
        kw = {"clock": self.clock, "wall_clock": self.clock, "workspace": self.workspace, "gains": self.gains}
        self.ref = ArmController(self.model, dynamics="reference", **kw)  # type: ignore[arg-type]
        self.fast = [ArmController(self.model, **kw)]  # type: ignore[arg-type]
        if self.numpy_law:
            self.fast.append(ArmController(self.model, dynamics=ReferenceDynamics(self.model), **kw))  # type: ignore[arg-type]
        self.every = [self.ref, *self.fast]

    def update(self, q: np.ndarray, qd: np.ndarray, dt: float, active: bool) -> np.ndarray:
        tau = self.ref.update(q, qd, dt, active)
        for c in self.fast:
            got = c.update(q, qd, dt, active)
            np.testing.assert_allclose(got, tau, rtol=0, atol=self.tol)
            np.testing.assert_array_equal(c.saturated, self.ref.saturated)
            np.testing.assert_allclose(c.integral(), self.ref.integral(), rtol=0, atol=self.tol)
            assert (c.mode, c.stale, c.floor_stops) == (self.ref.mode, self.ref.stale, self.ref.floor_stops)
            ref_r, got_r = self.ref.reference(), c.reference()
            assert (ref_r is None) == (got_r is None)
            if ref_r is not None:
                np.testing.assert_allclose(got_r, ref_r, rtol=0, atol=self.tol)
        return tau

    def set_point(self, point: np.ndarray) -> None:
        reports = [c.set_point(point) for c in self.every]
        assert len({(r.accepted, r.clamped) for r in reports}) == 1

    def goal(self, goal: np.ndarray) -> None:
        """Follow *goal* directly (set_point's effect without its IK: goals beyond the soft limits, far ones)."""
        for c in self.every:
            with c._lock:
                c._goal, c._target_stamp, c.mode, c._profile = goal.copy(), self.clock(), "follow", None

    def move_to(self, q: np.ndarray, vmax: float, amax: float) -> bool:
        """The move on every twin; False if they all refuse it (its path goes through the tabletop)."""
        durations = []
        for c in self.every:
            with contextlib.suppress(MoveRejected):
                durations.append(c.move_to(q, vmax, amax))
        assert len(durations) in (0, len(self.every)), "the twins disagree on the move"
        assert not durations or max(durations) - min(durations) < 1e-9
        return bool(durations)


EPISODES = ("set_point", "far_goal", "sweep", "goal_beyond_limit", "move", "hold", "stale", "inactive", "jumps")
SWEEP_START = np.array([0.0, 1.2, 0.0, 0.5, 0.0, 0.0, 0.0])  # the arm stretched out forward
# The random runs wander through every pose in the limits: the table's floor (its own test below) would stop
# most of them, and the cases they are after would not come up.
NO_FLOOR = Workspace(x=TABLE_WORKSPACE.x, y=TABLE_WORKSPACE.y, z=(-3.0, TABLE_WORKSPACE.z[1]))


def random_run(twins: Twins, seed: int, cycles: tuple[int, int] = (100, 300)) -> dict[str, int]:
    """Every episode of EPISODES once, in a random order, each a command and then *cycles* (random range)
    control cycles with dt in 1..4 ms and q tracking the reference; returns how often each case came up."""
    rng = np.random.default_rng(seed)
    p = arm_params(twins.model)
    lo, hi = twins.ref.limits
    seen = dict.fromkeys(("at_limit", "outside_limits", "saturated", "stale", "inactive", "hold", "follow", "move"), 0)
    q = (HOME_7G if twins.model == "wam7g" else HOME)[: p.n].copy()  # outside the soft limits (J2, J4)
    for _ in range(20):  # activated at home: held there, outside the soft limits
        twins.update(q + rng.normal(0.0, 1e-3, p.n), np.zeros(p.n), DT, True)
        seen["outside_limits"] += bool(np.any((twins.ref.reference() < lo) | (twins.ref.reference() > hi)))
    for episode in rng.permutation(EPISODES):
        active, jumps = True, episode == "jumps"
        ref = twins.ref.reference()
        assert ref is not None
        again = None  # the episode's directional point or goal, repeated (fresh) every 50 cycles
        if episode == "set_point" and p.n == 7:
            point = rng.uniform([0.2, -0.7, 0.0], [0.9, 0.7, 0.6])  # at times outside the workspace
            again = lambda point=point: twins.set_point(point)  # noqa: E731
        elif episode in ("set_point", "far_goal"):
            goal = np.clip(ref + rng.uniform(-1.5, 1.5, p.n), lo, hi)
            again = lambda goal=goal: twins.goal(goal)  # noqa: E731
        elif episode == "sweep":  # J1 with the arm stretched out: the elbow points outrun the Cartesian cap
            q = SWEEP_START[: p.n] + rng.normal(0.0, 0.05, p.n)
            twins.update(q, np.zeros(p.n), DT, False)  # inactive: the reference sits on the arm
            twins.update(q, np.zeros(p.n), DT, True)  # activated there: goals are taken from now on
            goal = q.copy()
            goal[0] += rng.choice([-0.45, 0.45])  # inside far_goal: at joint_vmax, not moveTo's speed
            again = lambda goal=goal: twins.goal(goal)  # noqa: E731
        elif episode == "goal_beyond_limit":  # from just inside a soft limit, a goal past it
            j = rng.integers(p.n)
            q = ref.copy()
            q[j] = hi[j] - 0.02
            twins.update(q, np.zeros(p.n), DT, False)  # inactive: the reference sits on the arm
            twins.update(q, np.zeros(p.n), DT, True)  # activated there: goals are taken from now on
            goal = q.copy()
            goal[j] = hi[j] + 0.3
            again = lambda goal=goal: twins.goal(goal)  # noqa: E731
        elif episode == "move":  # a random pose whose path stays above the table (others are refused)
            while not twins.move_to(rng.uniform(p.lower, p.upper), rng.uniform(0.3, 1.0), rng.uniform(0.5, 2.0)):
                pass
        elif episode == "hold":
            for c in twins.every:
                c.hold()
        elif episode == "stale":
            twins.goal(np.clip(ref + 0.2, lo, hi))
            twins.clock.t += 0.6  # past the 0.5 s timeout: the controller holds
        elif episode == "inactive":
            active = False
        for k in range(rng.integers(*cycles)):
            if again is not None and k % 50 == 0:
                again()
            dt = rng.uniform(1e-3, 4e-3)
            twins.clock.t += dt
            ref = twins.ref.reference()
            jump = jumps and rng.uniform() < 0.2  # a bad sample, or the arm pushed away: the PD saturates
            q = rng.uniform(p.lower, p.upper) if jump else ref + rng.normal(0.0, 3e-3, p.n)
            twins.update(q, rng.normal(0.0, 0.3, p.n), dt, active)
            seen["inactive"] += not active
            seen["stale"] += twins.ref.stale
            seen[twins.ref.mode] += 1
            seen["saturated"] += bool(twins.ref.saturated.any())
            r = twins.ref.reference()
            seen["at_limit"] += bool(np.any((r == lo) | (r == hi)))
            seen["outside_limits"] += bool(np.any((r < lo) | (r > hi)))
    return seen


@pytest.fixture
def count_cases(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Counts, in the fast law, the capped steps and the far goals (spies on control's functions)."""
    counts = {"capped": 0, "far": 0}
    scale_step, max_abs_difference = ctl.scale_step, ctl.max_abs_difference

    def spy_scale(*args):  # type: ignore[no-untyped-def]
        counts["capped"] += 1
        return scale_step(*args)

    def spy_far(a, b):  # type: ignore[no-untyped-def]
        d = max_abs_difference(a, b)
        counts["far"] += d > 0.5
        return d

    monkeypatch.setattr(ctl, "scale_step", spy_scale)
    monkeypatch.setattr(ctl, "max_abs_difference", spy_far)
    return counts


TWIN_GAINS = {
    "default": None,
    "plain": ctl.Gains.for_model("wam7w").plain(),
    "tuned": ctl.Gains.for_model("wam4", friction_scale=[2.0, 0.5, 1.0, 0.0], ki=[2700.0, 2500, 0, 1500], v_eps=0.005),
}


@pytest.mark.parametrize(
    ("model", "seed", "numpy_law", "gains"),
    [
        ("wam7w", 1, True, "default"),
        ("wam7w", 2, False, "default"),
        ("wam7g", 3, False, "default"),
        ("wam4", 4, True, "default"),
        ("wam7w", 5, False, "plain"),
        ("wam4", 6, False, "tuned"),
    ],
)
def test_fast_controller_gives_the_reference_torques(model, seed, numpy_law, gains, count_cases):
    """Both laws through every episode, with the compliant terms on (the default), off, and tuned: the same
    torques, saturation, integral and reference every cycle."""
    seen = random_run(Twins(model, numpy_law, workspace=NO_FLOOR, gains=TWIN_GAINS[gains]), seed)
    assert count_cases["capped"] > 0 and count_cases["far"] > 0  # every case of the law came up
    for case, n in seen.items():
        assert n > 0, (case, seen)


def test_fast_controller_follows_the_task_line_like_the_reference(count_cases):
    """follow mode with fresh targets, dt jittering 1..4 ms: the Cartesian cap acts, then the arm settles."""
    twins = Twins("wam7w")
    rng = np.random.default_rng(8)
    q = READY.copy()
    twins.update(q, np.zeros(7), DT, True)
    for k in range(1200):
        if k % 100 == 0:
            twins.set_point(np.array([0.5, rng.uniform(-0.4, 0.4), TASK_Z]))
        dt = rng.uniform(1e-3, 4e-3)
        twins.clock.t += dt
        q = twins.ref.reference() + rng.normal(0.0, 1e-3, 7)
        twins.update(q, rng.normal(0.0, 0.1, 7), dt, True)
        assert twins.ref.mode == "follow" and not twins.ref.stale
    assert count_cases["capped"] > 0


class FourMethods:
    """The least a dynamics object offers: the four methods (no ``beyond``: every step's speed is checked)."""

    def __init__(self, model: Model) -> None:
        self._numpy = ReferenceDynamics(model)

    def gravity(self, q):  # type: ignore[no-untyped-def]
        return self._numpy.gravity(q)

    def tool_position(self, q):  # type: ignore[no-untyped-def]
        return self._numpy.tool_position(q)

    def jacobian(self, q):  # type: ignore[no-untyped-def]
        return self._numpy.jacobian(q)

    def elbow_points(self, q):  # type: ignore[no-untyped-def]
        return self._numpy.elbow_points(q)


def test_fast_law_on_any_object_with_the_four_methods():
    clock = FakeClock()
    ref = ArmController(clock=clock, dynamics="reference")
    fast = ArmController(clock=clock, dynamics=FourMethods("wam7w"))
    rng = np.random.default_rng(6)
    for c in (ref, fast):
        c.update(SWEEP_START, np.zeros(7), DT, True)
    goal = SWEEP_START + np.array([0.45, 0.1, 0, -0.1, 0, 0, 0])
    for k in range(300):
        if k % 50 == 0:
            for c in (ref, fast):
                with c._lock:
                    c._goal, c._target_stamp, c.mode = goal.copy(), clock(), "follow"
        clock.t += DT
        q = ref.reference() + rng.normal(0.0, 1e-3, 7)
        qd = rng.normal(0.0, 0.1, 7)
        np.testing.assert_allclose(fast.update(q, qd, DT, True), ref.update(q, qd, DT, True), rtol=0, atol=1e-9)


def test_controller_dynamics_option():
    assert isinstance(ArmController().dynamics, ArmDynamics) and ArmController().fast
    ref = ArmController(dynamics="reference")
    assert isinstance(ref.dynamics, ReferenceDynamics) and not ref.fast
    custom = ArmController("wam4", dynamics=ReferenceDynamics("wam4"))
    assert custom.fast and custom.dynamics.model == "wam4"  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="dynamics"):
        ArmController(dynamics="pinocchio")  # type: ignore[arg-type]


@pytest.mark.parametrize("dynamics", ["mujoco", "reference"])
def test_update_returns_a_new_array_every_cycle(dynamics):
    c = ArmController(dynamics=dynamics, clock=FakeClock())
    q = READY.copy()
    first = c.update(q, np.zeros(7), DT, True)
    kept = first.copy()
    c.set_point(np.array([0.5, 0.3, TASK_Z]))
    second = c.update(q + 0.01, np.ones(7), DT, True)
    assert second is not first
    np.testing.assert_array_equal(first, kept)
    inactive = c.update(q, np.zeros(7), DT, False)
    np.testing.assert_allclose(inactive, kin.gravity_torques(q), rtol=0, atol=1e-9)  # gravity alone
    assert isinstance(c.saturated, np.ndarray) and c.saturated.dtype == bool and c.saturated.shape == (7,)
    ref = c.reference()
    assert isinstance(ref, np.ndarray) and ref.shape == (7,)
    with pytest.raises(MoveRejected, match="not active"):  # a move needs the arm active
        c.move_to(HOME)
    c.update(q, np.zeros(7), DT, True)
    assert c.move_to(HOME) > 0 and c.mode == "move"


# ----------------------------------------------- issue 16: every motion obeys the table and the Cartesian cap


def tool_z(q: np.ndarray) -> float:
    return float(kin.tool_position(q)[2]) + SHOULDER_HEIGHT


def elbow_speed(a: np.ndarray, b: np.ndarray, dt: float) -> float:
    (e0, b0), (e1, b1) = kin.elbow_points(a), kin.elbow_points(b)
    return float(max(np.linalg.norm(e1 - e0), np.linalg.norm(b1 - b0)) / dt)


def test_random_moves_never_take_the_tool_below_the_table_nor_the_elbow_past_the_cap() -> None:
    """The review's probe: 300 random in-limit `move`s from a pose over the table (4 went below the tabletop,
    the elbow reached 0.35 m/s against 0.25). Each move is refused with a reason or made, by both laws alike;
    every 60th is run to its end (4 ms cycles): the tool stays above the workspace's floor every cycle, the elbow points
    within the cap, and the move still ends at its goal (slowed, not cut short)."""
    twins = Twins("wam7w", numpy_law=False)
    rng = np.random.default_rng(16)
    start = READY.copy()
    twins.update(start, np.zeros(7), DT, True)
    floor, cap = twins.ref.floor, twins.ref.cartesian_vmax
    refused = made = capped = 0
    for k in range(300):
        goal = rng.uniform(JOINT_LOWER, JOINT_UPPER)
        try:
            twins.ref.move_to(goal, vmax=1.0, amax=2.0)  # fast moves: the cap has work to do
        except MoveRejected as err:
            assert "below the workspace's 0.05 m" in str(err)
            refused += 1
            with pytest.raises(MoveRejected):
                twins.fast[0].move_to(goal, vmax=1.0, amax=2.0)
            continue
        twins.fast[0].move_to(goal, vmax=1.0, amax=2.0)
        made += 1
        if k % 60:
            for c in twins.every:
                c.hold()
            continue
        prev, dt = twins.ref.reference(), 0.004
        while twins.ref.mode == "move":
            twins.clock.t += dt
            twins.update(prev, np.zeros(7), dt, True)  # the arm where its reference was
            ref = twins.ref.reference()
            assert tool_z(ref) >= floor - 1e-9, ("below the table", ref)
            speed = elbow_speed(prev, ref, dt)
            assert speed <= cap * (1 + 1e-3), ("elbow too fast", speed)
            capped += speed > 0.99 * cap
            prev = ref
        np.testing.assert_allclose(twins.ref.reference(), np.clip(goal, *twins.ref.limits), atol=1e-9)
    assert refused >= 4 and made >= 200 and capped > 0, (refused, made, capped)
    assert twins.ref.floor_stops == 0  # the paths were checked when the moves were asked


def test_a_follow_goal_through_the_table_stops_at_its_floor() -> None:
    """A goal whose joint path dips through the tabletop (set directly, as an IK goal could): the reference
    stops where the tool would go below the floor, in both laws, and a goal back up is followed again."""
    twins = Twins("wam7w", numpy_law=False)
    q0 = READY.copy()
    assert tool_z(q0) > 0.1
    twins.update(q0, np.zeros(7), DT, True)
    down = q0 + np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])  # the shoulder down: the tool through the table
    assert tool_z(down) < 0.0
    lowest = np.inf
    for k in range(1000):
        if k % 100 == 0:
            twins.goal(down)  # fresh: not a stale target
        twins.clock.t += DT
        q = twins.ref.reference()
        twins.update(q, np.zeros(7), DT, True)
        lowest = min(lowest, tool_z(twins.ref.reference()))
    assert twins.ref.floor_stops > 0 and lowest >= twins.ref.floor - 1e-9, lowest
    for k in range(1500):  # back up: free again
        if k % 100 == 0:
            twins.goal(q0)
        twins.clock.t += DT
        twins.update(twins.ref.reference(), np.zeros(7), DT, True)
    np.testing.assert_allclose(twins.ref.reference(), q0, atol=1e-3)


def test_commands_before_the_activation_edge_are_void() -> None:
    """Targets and moves that came while the arm was not active are refused, and what was commanded before
    an edge is dropped at it: activation holds where the arm is."""
    clock = FakeClock()
    c = ArmController(clock=clock, wall_clock=clock, dynamics="reference")
    q = READY.copy()
    c.update(q, np.zeros(7), DT, False)
    assert not c.set_point(np.array([0.5, 0.3, TASK_Z])).accepted
    with pytest.raises(MoveRejected, match="not active"):
        c.move_to(HOME)
    c.update(q, np.zeros(7), DT, True)  # the edge
    assert c.activated_at == clock.t and c.mode == "hold"
    stale = c.offer(np.array([0.5, 0.3, TASK_Z]), source="s", seq=1, stamp=clock.t - 0.01)
    assert not stale.accepted and "before the activation edge" in stale.reason
    assert c.offer(np.array([0.5, 0.3, TASK_Z]), source="s", seq=2, stamp=clock.t + 0.001).accepted
    assert c.mode == "follow" and c.arbiter.owner == "s"
    c.update(q, np.zeros(7), DT, False)  # idled: the goal and the owner go
    c.update(q, np.zeros(7), DT, True)
    assert c.mode == "hold" and c.arbiter.owner is None
    for _ in range(200):
        clock.t += DT
        c.update(q, np.zeros(7), DT, True)
    np.testing.assert_allclose(c.reference(), q, atol=1e-12)  # held where the arm was
