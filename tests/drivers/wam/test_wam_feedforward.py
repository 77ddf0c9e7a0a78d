"""The control law's compliant terms (friction feed-forward, integral with anti-windup) against attempts to
break them: saturation, a blocked arm winding the integral up, activation edges, hold, a reference at rest,
bad samples and bad configurations (docs/wam-model.md §9, control law: feed-forward terms).

Every controller test runs both laws (the numpy reference and the fast float law) on real dynamics; the
arm's measured pose is what the test feeds the controller, as the loop would from the encoders.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.wam_options import wam_option_problems
from hypothesis import given, settings
from hypothesis import strategies as st

from wamrt.arm import kinematics as kin
from wamrt.arm.params import CONTROL_SIGNAL_LIMIT, DAMPING, FRICTION, KD, KP, TORQUE_LIMIT
from wamrt.drivers.wam import control as ctl
from wamrt.drivers.wam.controller import ArmController
from wamrt.drivers.wam.options import WamOptions

DT = 0.002
READY = np.array([0.0, 1.2, 0.0, 2.0, 0.0, -0.1, 0.0])  # near the task line
CLAMP = ctl.INTEGRAL_LIMIT  # the default integral clamp per joint [N·m]
LAWS = ["reference", "mujoco"]  # the numpy law and the fast float law


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def controller(
    dynamics: str, gains: ctl.Gains | None = None, clock: Clock | None = None
) -> tuple[ArmController, Clock]:
    clock = clock or Clock()
    return ArmController(gains=gains, clock=clock, wall_clock=clock, dynamics=dynamics), clock  # type: ignore[arg-type]


def gravity(q: np.ndarray) -> np.ndarray:
    return kin.gravity_torques(q)


def wind_up(
    c: ArmController, clock: Clock, q_blocked: np.ndarray, offset: np.ndarray, cycles: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Activate at *q_blocked*, move the reference to ``q_blocked + offset`` while the arm stays where it is
    (blocked: the measured pose never changes), then hold there *cycles* cycles. Every cycle's torque,
    integral (after the cycle) and saturation flags; the integral never leaves its clamp."""
    c.update(q_blocked, np.zeros(7), DT, False)
    c.update(q_blocked, np.zeros(7), DT, True)
    c.move_to(q_blocked + offset, vmax=0.5, amax=2.0)
    torques, integrals, saturated = [], [], []
    while c.mode == "move" or cycles > 0:
        cycles -= c.mode != "move"
        clock.t += DT
        torques.append(c.update(q_blocked, np.zeros(7), DT, True))
        integrals.append(c.integral())
        saturated.append(c.saturated)
        assert np.all(np.abs(integrals[-1]) <= CLAMP + 1e-12), integrals[-1]
    return np.array(torques), np.array(integrals), np.array(saturated)


# ------------------------------------------------------------------------------------------ saturation


@settings(max_examples=200)
@given(
    err=st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7).map(np.array),
    ref_speed=st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7).map(np.array),
    qd=st.lists(st.floats(-5.0, 5.0), min_size=7, max_size=7).map(np.array),
    grav=st.lists(st.floats(-45.0, 45.0), min_size=7, max_size=7).map(np.array),
    integral=st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7).map(np.array),
    scale=st.floats(0.0, ctl.FRICTION_SCALE_MAX),
)
def test_the_torque_limits_hold_whatever_the_terms_add(err, ref_speed, qd, grav, integral, scale):
    """Gravity beyond the limits, the integral at its clamp, the friction feed-forward at twice the model:
    the total never exceeds the joint torque limits, in both laws, and saturated says where it was cut."""
    g = ctl.Gains(friction_scale=scale, ki=ctl.KI_RATE_MAX * KP)
    acc = integral * g.integral_limit
    tau, sat = ctl.joint_torques(READY, qd, READY + err, ref_speed, g, grav, integral=acc)
    got, got_sat, new = ctl.joint_torques_floats(
        READY.tolist(), qd.tolist(), (READY + err).tolist(), ref_speed.tolist(), grav.tolist(), g.law_floats(),
        acc.tolist(), DT,
    )  # fmt: skip
    for t in (tau, np.array(got)):
        assert np.all(np.abs(t) <= TORQUE_LIMIT), t
    np.testing.assert_array_equal(sat, got_sat)
    assert np.all(np.abs(new) <= g.integral_limit)
    np.testing.assert_array_equal(np.array(new)[sat], acc[sat])  # no integration while saturated


@pytest.mark.parametrize("dynamics", LAWS)
def test_a_blocked_arm_never_gets_more_than_the_torque_limits(dynamics):
    """The reference far from a blocked arm for 5 s: PD saturated, the integral frozen, the limits hold."""
    c, clock = controller(dynamics)
    torques, integrals, saturated = wind_up(c, clock, READY, np.array([0.4, -0.4, 0.4, -0.4, 0.4, 0.4, 0.4]), 2500)
    assert np.all(np.abs(torques) <= TORQUE_LIMIT)
    # J1-J6's PD clamped (the error far beyond what its clamp allows), so their integral is frozen all along;
    # J7 (kp 8: 3.2 N·m, inside its 5 N·m) integrates, up to its clamp and no further
    assert saturated[-2500:, :6].all() and not saturated[-2500:, 6].any()
    assert np.ptp(integrals[-2500:, :6], axis=0).max() == 0.0
    assert integrals[-1, 6] == CLAMP[6]


# --------------------------------------------------------------------------------------------- wind-up


@pytest.mark.parametrize("dynamics", LAWS)
def test_the_integral_of_a_blocked_arm_stays_within_its_clamp(dynamics):
    """The reference 0.02 rad from a blocked arm for 10 s: where the PD does not saturate (J1, J3-J7) the
    integral winds up to its clamp and no further; J2 (kp 2500: 50 N·m > its 20 N·m PD clamp) integrates
    only while its error is still below 8 mrad, on the way out, and is frozen from its saturation on."""
    c, clock = controller(dynamics)
    offset = np.full(7, 0.02)
    torques, integrals, saturated = wind_up(c, clock, READY, offset, cycles=5000)
    final = integrals[-1]
    free = np.array([True, False, True, True, True, True, True])
    np.testing.assert_allclose(final[free], CLAMP[free], rtol=0, atol=1e-12)  # at the clamp exactly
    assert saturated[-1, 1] and not saturated[-5000:, free].any()
    first = int(np.argmax(saturated[:, 1]))  # J2's first saturated cycle: from then on it never integrates
    assert saturated[first:, 1].all() and np.all(integrals[first:, 1] == integrals[first - 1, 1])
    assert 0.0 < abs(final[1]) < CLAMP[1]
    # the torque is gravity + the PD of the error + the clamped integral, and never more than the limits
    expected = gravity(READY) + np.clip(KP * offset, -CONTROL_SIGNAL_LIMIT, CONTROL_SIGNAL_LIMIT)
    np.testing.assert_allclose(torques[-1], expected + final, rtol=0, atol=1e-6)
    assert np.all(np.abs(torques) <= TORQUE_LIMIT)


@pytest.mark.parametrize("dynamics", LAWS)
def test_release_and_reactivation_after_wind_up_give_no_torque_step_beyond_the_clamp(dynamics):
    """Wound up against a block, the arm is released (it reaches its reference): the torque differs from
    the plain law's by the integral alone, at most the clamp. Idled and activated again there: the first
    active cycle is gravity + the PD of zero error, without the old integral."""
    c, clock = controller(dynamics)
    offset = np.array([0.02, 0.004, 0.02, 0.02, 0.02, 0.02, 0.02])  # J2 below its PD clamp too
    _, integrals, _ = wind_up(c, clock, READY, offset, cycles=3000)
    wound = integrals[-1]
    np.testing.assert_allclose(np.abs(wound), CLAMP, rtol=0, atol=1e-12)  # every joint at its clamp
    released = c.reference()
    assert released is not None
    clock.t += DT
    tau = c.update(released, np.zeros(7), DT, True)  # the arm at its reference: zero error, at rest
    step = tau - gravity(released)
    assert np.all(np.abs(step) <= CLAMP + 1e-9), step  # the integral's torque, no more
    np.testing.assert_allclose(step, wound, rtol=0, atol=1e-9)
    c.update(released, np.zeros(7), DT, False)  # idled
    first = c.update(released, np.zeros(7), DT, True)  # activated again: the edge
    np.testing.assert_allclose(first, gravity(released), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(c.integral(), 0.0)


@pytest.mark.parametrize("dynamics", LAWS)
def test_a_smaller_clamp_set_at_run_time_holds_at_once(dynamics):
    """Wound up to the default clamp, the gains swapped for a clamp a fifth as large: from the next cycle on
    the integral is within the new clamp, on the saturated joint (J2, its integral 0.89 N·m from the way
    out, above the new 0.8) as on the others."""
    c, clock = controller(dynamics)
    _, integrals, _ = wind_up(c, clock, READY, np.full(7, 0.02), cycles=2000)
    assert integrals[-1, 1] > 0.2 * CLAMP[1]
    c.gains = ctl.Gains(integral_limit=0.2 * CLAMP)
    ref = c.reference()
    for _ in range(3):
        clock.t += DT
        tau = c.update(READY, np.zeros(7), DT, True)
        assert c.saturated[1]
        np.testing.assert_allclose(np.abs(c.integral()), 0.2 * CLAMP, rtol=0, atol=1e-12)
        assert np.all(np.abs(tau) <= TORQUE_LIMIT)
    np.testing.assert_array_equal(c.reference(), ref)


# ------------------------------------------------------------------------------------ activation edges


@pytest.mark.parametrize("dynamics", LAWS)
@pytest.mark.parametrize("inactive_cycles", [1, 50])
def test_the_activation_edge_drops_the_integral(dynamics, inactive_cycles):
    """Wound up, idled, moved by hand while idle (a different pose), activated: the first active cycle's
    torque is gravity + PD of zero error (with the arm at rest: gravity alone, and with a velocity only its
    damping), never the old integral; it builds up again only from the new error."""
    c, clock = controller(dynamics)
    wind_up(c, clock, READY, np.full(7, 0.02), cycles=2000)
    assert np.abs(c.integral()).max() > 0.4
    moved = READY + np.array([0.1, -0.05, 0.1, 0.1, 0.1, 0.1, 0.1])
    for _ in range(inactive_cycles):
        clock.t += DT
        tau = c.update(moved, np.zeros(7), DT, False)
        np.testing.assert_allclose(tau, gravity(moved), rtol=0, atol=1e-9)  # gravity alone while idle
        np.testing.assert_array_equal(c.integral(), 0.0)
    clock.t += DT
    qd = np.full(7, 0.05)  # the arm still moving a little at the edge
    first = c.update(moved, qd, DT, True)
    np.testing.assert_allclose(first, gravity(moved) - KD * qd, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(c.integral(), 0.0)  # the error was zero: nothing integrated
    np.testing.assert_allclose(c.reference(), moved, rtol=0, atol=0)


@pytest.mark.parametrize("dynamics", LAWS)
def test_hold_drops_the_integral(dynamics):
    c, clock = controller(dynamics)
    wind_up(c, clock, READY, np.full(7, 0.02), cycles=500)
    assert np.abs(c.integral()).max() > 0.4
    c.hold()
    np.testing.assert_array_equal(c.integral(), 0.0)
    ref = c.reference()
    clock.t += DT
    tau = c.update(ref, np.zeros(7), DT, True)  # the arm at the held reference
    np.testing.assert_allclose(tau, gravity(ref), rtol=0, atol=1e-9)


@pytest.mark.parametrize("dynamics", LAWS)
def test_the_integral_does_not_grow_while_the_arm_is_idle(dynamics):
    """Idle for 5 s with the reference seated on an arm that sags (its pose changing every cycle): no
    integral ever accumulates, so activation starts from none."""
    c, clock = controller(dynamics)
    c.update(READY, np.zeros(7), DT, True)
    rng = np.random.default_rng(3)
    for k in range(2500):
        clock.t += DT
        q = READY + 0.01 * math.sin(k / 50) + rng.normal(0.0, 1e-3, 7)
        c.update(q, np.zeros(7), DT, False)
        np.testing.assert_array_equal(c.integral(), 0.0)


# ---------------------------------------------------------------------------------- friction at rest


def test_the_friction_feed_forward_is_zero_with_the_reference_at_rest():
    g = ctl.Gains(friction_scale=ctl.FRICTION_SCALE_MAX)
    np.testing.assert_array_equal(ctl.friction_feedforward(np.zeros(7), g), 0.0)
    tau, _ = ctl.joint_torques(READY, np.full(7, 0.3), READY, np.zeros(7), g, gravity(READY))
    np.testing.assert_array_equal(tau, ctl.joint_torques(READY, np.full(7, 0.3), READY, np.zeros(7), g.plain(),
                                                         gravity(READY))[0])  # fmt: skip
    got, _, _ = ctl.joint_torques_floats(
        READY.tolist(), [0.3] * 7, READY.tolist(), [0.0] * 7, gravity(READY).tolist(), g.law_floats(), [0.0] * 7, DT
    )
    np.testing.assert_array_equal(got, tau)
    # moving, it is the model's friction: Coulomb (nearly all of it past a few v_eps) plus viscous
    v = np.full(7, 0.2)
    np.testing.assert_allclose(ctl.friction_feedforward(v, ctl.Gains()), FRICTION * np.tanh(10) + DAMPING * v)
    np.testing.assert_allclose(ctl.friction_feedforward(-v, ctl.Gains()), -ctl.friction_feedforward(v, ctl.Gains()))
    # the smooth sign: continuous through zero, no jump however small the speed
    tiny = ctl.friction_feedforward(np.full(7, 1e-6), ctl.Gains())
    assert np.all(np.abs(tiny) < 1e-4 * FRICTION + 1e-12)


@pytest.mark.parametrize("dynamics", LAWS)
def test_a_held_reference_gets_no_friction_torque(dynamics):
    """Holding (the reference at rest), the law with friction feed-forward gives the plain law's torques,
    cycle for cycle, whatever the arm's measured velocity (the measured one never enters the term)."""
    with_ff, clock = controller(dynamics, ctl.Gains(integral_on=False))
    plain, _ = controller(dynamics, ctl.Gains().plain(), clock)
    rng = np.random.default_rng(5)
    for _ in range(500):
        clock.t += DT
        q, qd = READY + rng.normal(0.0, 2e-3, 7), rng.normal(0.0, 0.5, 7)
        np.testing.assert_array_equal(with_ff.update(q, qd, DT, True), plain.update(q, qd, DT, True))


# ---------------------------------------------------------------------------------------- bad samples


def test_a_bad_sample_does_not_poison_the_integral():
    """A NaN or infinite error for one cycle (a corrupt sample): the integral keeps its value, in both laws."""
    g = ctl.Gains()
    acc = 0.5 * g.integral_limit
    for bad in (math.nan, math.inf, -math.inf):
        q = READY.copy()
        q[2] = bad
        _, sat = ctl.joint_torques(q, np.zeros(7), READY, np.zeros(7), g, gravity(READY), integral=acc)
        new = ctl.integral_step(acc, READY, q, sat, g, DT)
        _, _, got = ctl.joint_torques_floats(
            q.tolist(), [0.0] * 7, READY.tolist(), [0.0] * 7, gravity(READY).tolist(), g.law_floats(), acc.tolist(),
            DT,
        )  # fmt: skip
        for n in (new, np.array(got)):
            assert np.all(np.isfinite(n)) and n[2] == acc[2], (bad, n)
    for dt in (math.nan, -1.0, 0.0):  # a clock gone wrong integrates nothing
        assert ctl.integral_dt(dt) == 0.0
    assert ctl.integral_dt(5.0) == ctl.INTEGRAL_DT_MAX


# ------------------------------------------------------------------------------- gains and the options


def test_out_of_bounds_gains_are_refused_naming_the_field():
    for kw, says in [
        ({"ki": 4.0 * KP}, "ki out of bounds at J1 = 3600"),
        ({"ki": -1.0}, "ki out of bounds"),
        ({"integral_limit": 0.3 * TORQUE_LIMIT}, "integral_limit out of bounds"),
        ({"integral_limit": math.nan}, "integral_limit out of bounds"),
        ({"friction_scale": [1, 1, 1, 2.5, 1, 1, 1]}, "friction_scale out of bounds at J4 = 2.5"),
        ({"v_eps": 0.0}, "v_eps = 0"),
        ({"v_eps": math.inf}, "v_eps = inf"),
        ({"ki": [1.0, 2.0]}, "ki must have 7 entries"),
        ({"viscous": 100.0}, "viscous out of bounds"),
    ]:
        with pytest.raises(ValueError, match=r"(?s)" + says.replace("(", r"\(")):
            ctl.Gains(**kw)
    ctl.Gains(ki=ctl.KI_RATE_MAX * KP, integral_limit=0.25 * TORQUE_LIMIT, friction_scale=0.0, v_eps=0.5)


config_problems = wam_option_problems


@pytest.mark.parametrize(
    ("options", "says"),
    [
        ({"ki": 1e6}, "ki out of bounds"),
        ({"integral_limit_nm": [5.0, 5, 5, 5, 5, 5, 5]}, "integral_limit_nm out of bounds at J3 = 5 N·m, J4"),
        ({"friction_scale": 3.0}, "friction_scale out of bounds"),
        ({"friction_v_eps": 0.0}, "friction_v_eps = 0"),
        ({"friction_v_eps": math.nan}, "friction_v_eps = nan"),
        ({"ki": [1.0, 2.0, 3.0]}, "all have 4 (wam4) or all 7 entries, got lengths [3]"),
        ({"ki": [1.0] * 4, "friction_scale": [1.0] * 7}, "all have 4 (wam4) or all 7 entries"),
    ],
)
def test_config_check_refuses_unsafe_compliant_terms(options, says):
    found = config_problems(**options)
    assert found and all("$.nodes[0].options" in p for p in found), found
    assert any(says in p for p in found), found


def test_the_options_make_the_gains_and_switch_each_term_off():
    o = WamOptions()
    assert o.friction_feedforward and o.integral  # on by default
    g = o.gains("wam7w")
    np.testing.assert_array_equal(g.ki, ctl.KI_RATE * KP)
    np.testing.assert_array_equal(g.integral_limit, CLAMP)
    assert config_problems(friction_feedforward=False, integral=False) == []
    off = WamOptions(friction_feedforward=False, integral=False).gains("wam7w")
    np.testing.assert_array_equal(off.coulomb_ff, 0.0)
    np.testing.assert_array_equal(off.ki_used, 0.0)
    tuned = WamOptions(friction_scale=[0.5, 1, 1, 1], ki=[900.0, 2500, 600, 500], integral_limit_nm=1.0).gains("wam4")
    np.testing.assert_array_equal(tuned.coulomb_ff, [0.15, 0.3, 0.15, 0.15])
    np.testing.assert_array_equal(tuned.integral_limit, 1.0)
    with pytest.raises(ValueError, match="ki must have 7 entries"):  # a wam4 list on a 7-DOF arm
        WamOptions(ki=[900.0, 2500, 600, 500]).gains("wam7w")
