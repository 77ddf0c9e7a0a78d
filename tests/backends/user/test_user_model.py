"""The user's intervention at trajectory level (wamrt.backends.user.model) against docs/design.md §4, Algorithm 1."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from wamrt.backends.user import model as um
from wamrt.task import DUAL, SINGLE, Task, nearest_after, shared_connect

SEEDS = range(150)


def along(arm, xy):
    u = np.subtract(arm.end, arm.start)
    return (np.asarray(xy) - np.asarray(arm.start)) @ (u / np.linalg.norm(u))


# ------------------------------------------------------------------------------------------- skills


def test_skill_at_hits_the_presets_and_interpolates():
    for f, name in ((0.0, "first_time"), (0.5, "intermediate"), (1.0, "practised")):
        s, p = um.skill_at(f), um.PRESETS[name]
        for fl in fields(um.Skill):
            if fl.name != "name":
                assert getattr(s, fl.name) == pytest.approx(getattr(p, fl.name))
    mid = um.skill_at(0.25)
    lo, hi = um.PRESETS["first_time"], um.PRESETS["intermediate"]
    assert mid.margin_sd_m == pytest.approx(0.5 * (lo.margin_sd_m + hi.margin_sd_m))
    assert um.skill_at(-3.0) == um.skill_at(0.0) and um.skill_at(7.0) == um.skill_at(1.0)
    assert um.as_skill("practised") is um.PRESETS["practised"]
    assert um.as_skill(1.0).speed_mps == pytest.approx(um.PRESETS["practised"].speed_mps)
    with pytest.raises(KeyError, match="presets"):
        um.as_skill("expert")


def test_presets_go_from_hesitant_to_practised():
    first, mid, best = (um.PRESETS[k] for k in ("first_time", "intermediate", "practised"))
    for name in ("reaction_s", "margin_sd_m", "wide_p", "overshoot", "tremor_m", "latency_s", "rejoin_m"):
        assert getattr(first, name) >= getattr(mid, name) >= getattr(best, name), name
    assert first.speed_mps < mid.speed_mps < best.speed_mps
    assert best.hold_s > um.HOLD_S  # the raise is held longer than the gesture's hold time


# ------------------------------------------------------------------------------------------ the plan


def test_min_jerk_profile():
    s = np.linspace(-0.5, 1.5, 201)
    y = um.min_jerk(s)
    assert y[0] == 0.0 and y[-1] == 1.0
    assert np.all(np.diff(y) >= 0.0)
    assert um.min_jerk(np.array(0.5)) == pytest.approx(0.5)


def test_plan_is_deterministic_per_seed():
    a = um.plan_task(DUAL, "first_time", np.random.default_rng(5))
    b = um.plan_task(DUAL, "first_time", np.random.default_rng(5))
    c = um.plan_task(DUAL, "first_time", np.random.default_rng(6))
    for arm in ("arm1", "arm2"):
        np.testing.assert_array_equal(a[arm].path, b[arm].path)
        assert a[arm].cut == b[arm].cut
    assert not np.array_equal(a["arm1"].path, c["arm1"].path)


@pytest.mark.parametrize("skill", ["first_time", "intermediate", "practised"])
def test_trigger_comes_from_the_tool_approaching_the_first_bottle(skill):
    arm = SINGLE.arms[0]
    line = arm.line()
    for seed in range(20):
        p = um.plan_intervention(arm, skill, np.random.default_rng(seed))
        gap = along(arm, arm.bottle_xy[0]) - along(arm, line)
        assert gap[p.decide] <= p.timing.lead_m < gap[p.decide - 1]  # the first point within the lead
        t_trigger = p.decide / 10.0 + p.timing.reaction_s
        assert p.trigger == int(np.floor(t_trigger * 10.0 + 1e-9))
        assert p.decide <= p.trigger < p.cut < 100
        assert p.cut == int(np.floor((t_trigger + p.timing.detect_delay_s()) * 10.0 + 1e-9))


def test_path_starts_at_the_cut_runs_at_10_hz_and_ends_near_the_line_past_the_bottles():
    arm = SINGLE.arms[0]
    for seed in range(30):
        p = um.plan_intervention(arm, "practised", np.random.default_rng(seed))
        np.testing.assert_array_equal(p.path[0], arm.line()[p.cut])
        np.testing.assert_allclose(np.diff(p.t), 0.1)
        assert along(arm, p.end) > along(arm, arm.bottle_xy[-1]) + 0.05
        assert abs(p.end[0] - 0.5) < 0.03  # back near the line x = 0.5
        assert np.linalg.norm(p.path[-1] - p.end) < 0.02  # still at the end when the hand goes up
        assert p.path[:, 0].max() > 0.6  # out past the bottles on the +x side
        np.testing.assert_allclose(p.steering.displacement(np.array(0.0)), 0.0, atol=1e-12)
        np.testing.assert_allclose(p.steering.start + p.steering.clean(np.array(1e3)), p.end, atol=1e-12)


def _hand_at(plan, arm, bottle_along: float) -> np.ndarray:
    """The hand's displacement (camera frame) since the cut when the clean path is level with *bottle_along*."""
    i = int(np.argmin(np.abs(along(arm, plan.clean) - bottle_along)))
    d = plan.clean[i] - plan.clean[0]
    return arm.camera_to_robot.T @ np.array([*d, 0.0])


def test_detour_side_makes_both_hands_push_forward_in_the_dual_task():
    """Habit +1: beside the first bottle both hands push towards the camera; beside the last both pull back (the
    S, mirrored between the arms: each arm's frame is the other's turned 180°)."""
    plans = um.plan_task(DUAL, "practised", np.random.default_rng(3))
    assert plans["arm1"].cut == plans["arm2"].cut  # one gesture stops both arms
    assert len(plans["arm1"].path) == len(plans["arm2"].path)
    for arm in DUAL.arms:
        first, last = along(arm, arm.bottle_xy[0]), along(arm, arm.bottle_xy[-1])
        assert _hand_at(plans[arm.arm], arm, first)[2] < -0.08  # towards the camera
        assert _hand_at(plans[arm.arm], arm, last)[2] > 0.0  # and back the other way past the last bottle
    assert plans["arm2"].clean[:, 0].min() < 0.4  # arm 2 goes round towards its own base first


def lateral(arm, xy) -> np.ndarray:
    """Signed offset of points from the arm's line along its outward normal (um.line_frame)."""
    origin, _, n = um.line_frame(arm)
    return (np.asarray(xy) - origin) @ n


def test_corrections_are_s_shaped_the_lateral_offset_changes_sign_between_the_bottles():
    for task in (SINGLE, DUAL):
        for seed in range(60):
            samples = um.corrected_sample(task, "practised", np.random.default_rng(seed))
            signs = []
            for arm in task.arms:
                s = samples[arm.arm]
                pos = along(arm, s.modified)
                off = lateral(arm, s.modified)
                at = [off[np.argmin(np.abs(pos - along(arm, b)))] for b in arm.bottle_xy]
                assert at[0] * at[-1] < 0, (task.name, seed, arm.arm, at)  # one side, then the other
                assert min(abs(at[0]), abs(at[-1])) > um.PRESETS["practised"].margin_m - 0.05
                signs.append(np.sign(at[0]))
            assert len(set(signs)) == 1  # dual: the same S in each arm's own frame (mirrored in the room)


def test_the_habit_picks_the_side_and_a_novice_changes_sides():
    def first_side(skill, habit, seed):
        s = um.corrected_sample(SINGLE, skill, np.random.default_rng(seed), habit=habit)["arm1"]
        arm = SINGLE.arms[0]
        pos = along(arm, s.modified)
        return np.sign(lateral(arm, s.modified)[np.argmin(np.abs(pos - along(arm, arm.bottle_xy[0])))])

    for habit in (1, -1):
        assert all(first_side("practised", habit, seed) == habit for seed in range(40))  # switch_p = 0
    switched = np.mean([first_side("first_time", 1, seed) == -1 for seed in range(300)])
    p = um.PRESETS["first_time"].switch_p
    assert abs(switched - p) < 3 * np.sqrt(p * (1 - p) / 300)  # mirrored at the documented rate


@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=lambda t: t.name)
def test_first_time_users_knock_bottles_at_the_documented_rate(task: Task):
    """um.NOVICE_KNOCK_RATE was measured on seeds 0..299; other seeds must agree within 3 binomial sd."""
    seeds = range(1000, 1300)
    knocked = [
        any(s.knocked for s in um.corrected_sample(task, "first_time", np.random.default_rng(seed)).values())
        for seed in seeds
    ]
    p = um.NOVICE_KNOCK_RATE[task.name]
    assert abs(np.mean(knocked) - p) < 3 * np.sqrt(p * (1 - p) / len(seeds))
    practised = [
        any(s.knocked for s in um.corrected_sample(task, "practised", np.random.default_rng(seed)).values())
        for seed in seeds
    ]
    assert np.mean(practised) <= 0.05 < p  # familiarity makes the knocks rare


def test_novice_failure_modes_are_drawn_from_the_skill():
    novice, practised = um.PRESETS["first_time"], um.PRESETS["practised"]
    rng = np.random.default_rng(0)
    intents = [um.draw_path(novice, rng) for _ in range(400)]
    grazes = np.mean([i.graze >= 0 for i in intents])
    assert abs(grazes - novice.graze_p) < 0.07
    assert all((i.margin_in, i.margin_out)[i.graze] == novice.graze_m for i in intents if i.graze >= 0)
    assert abs(np.mean([i.hesitate_s > 0 for i in intents]) - novice.hesitate_p) < 0.07
    calm = [um.draw_path(practised, rng) for _ in range(100)]
    assert all(i.graze < 0 and i.hesitate_s == 0 for i in calm)


def test_posture_always_within_the_fsm_deadline():
    for seed in range(200):
        t = um.draw_timing(um.PRESETS["first_time"], np.random.default_rng(seed))
        gesture = (um.RAISE_DETECT_FRACTION * t.raise_s) + um.HOLD_S
        posture = t.raise_s + t.hold_s + t.posture_s
        assert posture - gesture < um.POSTURE_WINDOW_S


# -------------------------------------------------------------------------------- corrected sample


def test_segment_distance_and_length():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    d = um.segment_distances(pts, np.array([[0.5, 0.05], [2.0, 0.5], [0.0, -1.0]]))
    np.testing.assert_allclose(d, [0.05, 1.0, 1.0])
    assert um.path_length(pts) == pytest.approx(2.0)


@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=lambda t: t.name)
def test_corrected_sample_segments_are_consistent(task: Task):
    for seed in range(40):
        samples = um.corrected_sample(task, um.skill_at(seed / 39), np.random.default_rng(seed))
        assert list(samples) == [a.arm for a in task.arms]
        cuts = {s.cut for s in samples.values()}
        assert len(cuts) == 1
        for arm in task.arms:
            s = samples[arm.arm]
            n = len(s.original)
            assert 0 < s.cut < s.connect < n
            np.testing.assert_array_equal(s.original, arm.line(task.n_points))
            np.testing.assert_array_equal(s.points[: s.cut + 1], s.original[: s.cut + 1])
            np.testing.assert_array_equal(s.points[len(s.points) - (n - s.connect) :], s.original[s.connect :])
            np.testing.assert_array_equal(s.points[s.cut + 1 : s.cut + 1 + len(s.modified)], s.modified)
            np.testing.assert_array_equal(s.modified, s.intervention.path[1:])
            # the segments join: the modified part leaves the cut point and ends next to I_con
            assert np.linalg.norm(s.modified[0] - s.original[s.cut]) < 0.01
            gap = np.linalg.norm(s.original[s.cut + 1 :] - s.modified[-1], axis=1)
            assert gap.min() < 0.06
            assert s.length == pytest.approx(um.path_length(s.points))
            assert set(s.knocked) <= set(arm.bottles)
            assert s.knocked == tuple(
                k for k, d in zip(um.bottle_names(arm), s.clearance, strict=True) if d < task.clearance
            )
        # one I_con for every arm: the FSM's rule, the index of the arm closest to its own trajectory
        nearest = {a: nearest_after(s.original, s.modified[-1], s.cut) for a, s in samples.items()}
        assert {s.connect for s in samples.values()} == {shared_connect(nearest)}


def test_practised_users_make_shorter_cleaner_detours_than_first_time_users():
    stats = {}
    for name in ("first_time", "intermediate", "practised"):
        lengths, knocks, clear = [], [], []
        for seed in SEEDS:
            s = um.corrected_sample(SINGLE, name, np.random.default_rng(seed))["arm1"]
            lengths.append(s.length)
            knocks.append(len(s.knocked))
            clear.append(s.clearance.min())
        stats[name] = (np.mean(lengths), np.mean(knocks), np.median(clear))
    first, mid, best = stats["first_time"], stats["intermediate"], stats["practised"]
    assert best[0] < mid[0] < first[0]  # path length
    assert best[1] <= mid[1] < first[1]  # knocks per trial
    assert first[1] > 0.1  # first-time users do clip bottles sometimes
    assert best[1] < 0.03
    # a clean S keeps the tool ≥ 9 cm from the centres (it crosses midway: at most 0.1 m from both bottles)
    assert best[2] >= 0.09
    # an S round two bottles 0.2 m apart is longer than Table 1's ~1 m path (docs/learning.md §7.1)
    assert 1.1 < best[0] < 1.35


def test_first_time_users_sometimes_make_long_detours():
    widest = [
        um.corrected_sample(SINGLE, "first_time", np.random.default_rng(seed))["arm1"].points[:, 0].max()
        for seed in range(60)
    ]
    assert max(widest) > 0.8  # 0.3 m out from the line
    assert np.median(widest) < 0.7


def test_shortcuts_give_the_same_floats_as_the_direct_formulas():
    """The per-sample shortcuts of the user model (min-jerk evaluated only while moving, the tremor's x, y alone,
    distances and lengths per coordinate) give bit for bit what the direct vector formulas give."""
    rng = np.random.default_rng(3)
    s = rng.uniform(-0.5, 1.5, (60, 10))
    s[::7, 3], s[::5, 2] = 0.0, 1.0
    assert um._min_jerk_active(s).tobytes() == um.min_jerk(s).tobytes()
    intent = um.draw_path(um.PRESETS["first_time"], rng)
    tau = um.follow_samples(9.0, 10.0)
    full = um.tremor(intent.tremor_freq, intent.tremor_amp, intent.tremor_phase, tau)
    planar = um._planar_tremor(intent.tremor_freq, intent.tremor_amp, intent.tremor_phase, tau)
    assert planar.tobytes() == np.ascontiguousarray(full[:, :2]).tobytes()
    points = np.cumsum(rng.normal(0.0, 0.05, (80, 2)), axis=0)
    centres = rng.normal(0.0, 0.3, (3, 2))
    a, ab = points[:-1], np.diff(points, axis=0)
    t = np.clip(((centres[:, None, :] - a) * ab).sum(axis=-1) / np.maximum((ab * ab).sum(axis=1), 1e-18), 0.0, 1.0)
    direct = np.linalg.norm(centres[:, None, :] - (a + t[..., None] * ab), axis=-1).min(axis=1)
    assert um.segment_distances(points, centres).tobytes() == direct.tobytes()
    assert um.path_length(points) == float(np.linalg.norm(ab, axis=1).sum())
