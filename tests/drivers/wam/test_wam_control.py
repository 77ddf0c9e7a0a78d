"""The WAM driver's pure control functions (wamrt.drivers.wam.control) against DESIGN §4-5, wam-model.md §2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wamrt.drivers import kinematics as kin
from wamrt.drivers.wam import control as ctl
from wamrt.drivers.wam_params import HOME, JOINT_LOWER, JOINT_UPPER, SHOULDER_HEIGHT, TORQUE_LIMIT

DT = 0.002  # the driver's 2 ms cycle (DESIGN §5)
TASK_Z = 0.15  # tool plate above the tabletop (DESIGN §4)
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


@settings(max_examples=100)
@given(err=joint_vectors, derr=joint_vectors, grav=st.lists(st.floats(-40, 40), min_size=7, max_size=7))
def test_joint_torques_bounds(err, derr, grav):
    g = ctl.Gains()
    grav = np.array(grav)
    tau, sat = ctl.joint_torques(np.zeros(7), np.zeros(7), err, derr, g, grav)
    assert np.all(np.abs(tau) <= TORQUE_LIMIT)
    pd = g.kp * err + g.kd * derr
    pd_c = np.clip(pd, -g.limit, g.limit)
    np.testing.assert_allclose(tau, np.clip(grav + pd_c, -TORQUE_LIMIT, TORQUE_LIMIT))
    np.testing.assert_array_equal(sat, (np.abs(pd) > g.limit) | (np.abs(grav + pd_c) > TORQUE_LIMIT))


# ---------------------------------------------------------------------------------------- workspace


def test_workspace_clamp_clamps_and_flags():
    inside = np.array([0.5, 0.1, TASK_Z])
    p, flag = ctl.clamp_to_workspace(inside)
    np.testing.assert_array_equal(p, inside)
    assert not flag
    pts = np.array([[1.2, 0.0, TASK_Z], [0.5, -0.9, TASK_Z], [0.5, 0.0, -0.1], [0.0, 2.0, 3.0], inside])
    p, flag = ctl.clamp_to_workspace(pts)
    np.testing.assert_allclose(p[:4], [[0.85, 0, TASK_Z], [0.5, -0.6, TASK_Z], [0.5, 0, 0.05], [0.25, 0.6, 0.5]])
    np.testing.assert_array_equal(flag, [True, True, True, True, False])
    ws = ctl.Workspace(x=(0.4, 0.6), y=(-0.1, 0.1), z=(0.1, 0.2))
    p, flag = ctl.clamp_to_workspace([0.5, 0.5, 0.5], ws)
    np.testing.assert_allclose(p, [0.5, 0.1, 0.2])
    assert flag
    with pytest.raises(ValueError):
        ctl.Workspace(x=(1.0, 0.0))


def test_robot_and_base_frames():
    p = np.array([0.5, 0.2, TASK_Z])
    np.testing.assert_allclose(ctl.robot_to_base(p), [0.5, 0.2, TASK_Z - SHOULDER_HEIGHT])
    np.testing.assert_allclose(ctl.base_to_robot(ctl.robot_to_base(p)), p)


@given(st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_workspace_clamp_properties(point):
    p, flag = ctl.clamp_to_workspace(point)
    ws = ctl.TABLE_WORKSPACE
    assert np.all((p >= ws.lower) & (p <= ws.upper))
    assert bool(flag) == (not np.array_equal(p, point))
    p2, flag2 = ctl.clamp_to_workspace(p)
    np.testing.assert_array_equal(p2, p)
    assert not flag2


# ------------------------------------------------------------------------------------------- goals


def test_goal_from_point_on_the_task_line():
    pts = task_line()
    goals, ok = ctl.goal_from_point(pts, "wam7w", READY)
    assert ok.all()
    tool = kin.fk(goals)
    np.testing.assert_allclose(ctl.base_to_robot(tool[..., :3, 3]), pts, atol=1e-6)
    np.testing.assert_allclose(tool[..., :3, 2], np.broadcast_to(kin.DOWN, pts.shape), atol=1e-9)
    assert kin.within_limits(goals).all()
    for p in pts[::10]:  # one point at a time, as the driver does
        q, ok1 = ctl.goal_from_point(p, "wam7w", READY)
        assert ok1
        np.testing.assert_allclose(ctl.base_to_robot(kin.tool_position(q)), p, atol=1e-6)


def test_goal_from_point_clamps_first():
    q, ok = ctl.goal_from_point([0.5, -0.2, -0.3], "wam7w", READY)  # below the table
    assert ok
    np.testing.assert_allclose(ctl.base_to_robot(kin.tool_position(q)), [0.5, -0.2, 0.05], atol=1e-6)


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
