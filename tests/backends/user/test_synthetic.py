"""The synthetic user (wamrt.backends.user.synthetic): phases, postures, eq. 2 steering, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.backends.user import synthetic as syn
from wamrt.backends.user.body import REQUIRED
from wamrt.backends.user.model import POSTURE_WINDOW_S, corrected_sample, path_length
from wamrt.intervention import offline
from wamrt.messages import SkeletonFrame
from wamrt.task import DUAL, SINGLE, nearest_after, shared_connect


def joint(frame: SkeletonFrame, name: str) -> np.ndarray:
    j = frame.joints[name]
    return np.array([j.x, j.y, j.z])


@pytest.fixture(scope="module")
def single_run() -> tuple[syn.SyntheticUser, offline.Rollout]:
    user = syn.SyntheticUser("single", "intermediate", seed=4)
    return user, offline.rollout(user)


@pytest.fixture(scope="module")
def dual_run() -> tuple[syn.SyntheticUser, offline.Rollout]:
    user = syn.SyntheticUser("dual", "first_time", seed=2)
    return user, offline.rollout(user)


def test_watches_until_the_tool_comes_near_the_first_bottle():
    user = syn.SyntheticUser("single", "practised", seed=1)
    for k in range(40):  # tool far from the bottle: no decision
        user.observe_tool("arm1", (0.5, 0.4 - 0.001 * k), k / 30)
        user.step(k / 30)
    assert user.timeline is None and user.phase == "watching"
    t = 2.0
    user.observe_tool("arm1", (0.5, user.timing.lead_m - 0.001), t)
    assert user.timeline is not None and user.timeline.decide == t
    assert user.timeline.raise_start == pytest.approx(t + user.timing.reaction_s)


def test_reacts_to_the_tool_it_sees():
    """A slower robot reaches the lead distance later, so the user raises the hand later."""
    starts = []
    for speed in (1.0, 0.5):
        user = syn.SyntheticUser("single", "practised", seed=3)
        for k in range(600):
            t = k / 30
            user.observe_tool("arm1", (0.5, 0.4 - 0.08 * speed * t), t)
            if user.timeline is not None:
                break
        starts.append(user.timeline.raise_start)
    assert starts[1] > starts[0] + 1.0


def test_phases_in_order_and_both_gestures(single_run):
    _, run = single_run
    phases = [tk.truth.phase for tk in run.ticks]
    order = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert order == list(syn.PHASES)
    events = [(tk.t, e.gesture) for tk in run.ticks for e in tk.events]
    assert [g for _, g in events] == ["right_hand_raised", "right_hand_lowered"] * 2
    modes = [tk.mode for tk in run.ticks]
    assert modes[-1] == "done" and "follow" in modes


def test_watching_hands_are_low_and_the_raised_hand_is_clearly_above_the_head(single_run):
    user, run = single_run
    tl = user.timeline
    for tk in run.ticks:
        j = tk.truth.joints
        if tk.truth.phase == "watching":
            assert j["right_hand"][1] < j["torso"][1] and j["left_hand"][1] < j["torso"][1]
    up = [tk for tk in run.ticks if tk.truth.hand_above_head]
    first = [tk.t for tk in up if tk.t < tl.lower_start]
    assert first[-1] - first[0] >= 0.5 + 0.2  # held well beyond the gesture's hold time
    top = max(tk.truth.joints["right_hand"][1] - tk.truth.joints["head"][1] for tk in up)
    assert top > 0.25
    # the raised hand is the right one: on the camera's -x side of the head
    assert all(tk.truth.joints["right_hand"][0] < tk.truth.joints["head"][0] for tk in up if tk.t < tl.lower_start)


def test_stands_two_metres_or_more_away_in_view():
    for seed in range(20):
        user = syn.SyntheticUser("single", "practised", seed)
        assert 2.0 <= user.body.distance <= 2.5
        assert abs(user.body.x) < 0.3


def test_wheel_posture_within_two_seconds_of_the_gesture(single_run):
    user, run = single_run
    tl = user.timeline
    t_gesture = next(tk.t for tk in run.ticks if any(e.gesture == "right_hand_raised" for e in tk.events))
    assert tl.posture - t_gesture < POSTURE_WINDOW_S
    t_follow = next(tk.t for tk in run.ticks if tk.mode == "follow")  # the rig takes p_h0 after the window
    assert t_follow == pytest.approx(t_gesture + POSTURE_WINDOW_S, abs=0.04)
    assert t_follow < tl.steer
    j = user.truth_at(tl.posture).joints
    r, left, torso = j["right_hand"], j["left_hand"], j["torso"]
    assert 0.3 <= np.linalg.norm(r - left) <= 0.4
    assert r[2] < torso[2] - 0.25 and left[2] < torso[2] - 0.25  # in front of the body
    assert abs(r[1] - left[1]) < 0.02
    chest = j["right_shoulder"][1]
    assert chest - 0.35 < r[1] < chest  # chest height
    assert r[0] < left[0]  # right hand on the camera's -x side


@pytest.mark.parametrize("which", ["single_run", "dual_run"])
def test_hands_follow_eq2(which, request):
    """Hand displacement = camera_to_robot⁻¹ @ intended tool displacement; both hands in the single task,
    right → arm 1 and left → arm 2 in the dual task."""
    user, _ = request.getfixturevalue(which)
    tl = user.timeline
    t0 = tl.follow
    h0 = user.truth_at(t0).joints
    tools0 = user.truth_at(t0).tool
    hands = {"arm1": "right_hand", "arm2": "left_hand"}
    for t in np.linspace(t0, tl.release_start - 1e-6, 25):
        truth = user.truth_at(t)
        for arm in user.task.arms:
            names = ["right_hand", "left_hand"] if user.task.name == "single" else [hands[arm.arm]]
            tool_d = truth.tool[arm.arm] - tools0[arm.arm]
            for name in names:
                d = truth.joints[name] - h0[name]
                np.testing.assert_allclose((arm.camera_to_robot @ d)[:2], tool_d, atol=1e-9)
    # before p_h0 (the FSM's posture window) the hands hold the wheel: no motion to lose
    held = [user.truth_at(t).joints["right_hand"] for t in np.linspace(tl.posture, tl.follow, 10)]
    assert np.ptp(np.array(held), axis=0).max() < 0.01
    assert tl.steer - tl.follow >= 0.25


def test_release_raise_is_straight_up(dual_run):
    user, _ = dual_run
    tl = user.timeline
    before = user.truth_at(tl.release_start).joints["right_hand"]
    for t in np.linspace(tl.release_start, tl.release_lower, 10):
        now = user.truth_at(t).joints["right_hand"]
        np.testing.assert_allclose(now[[0, 2]], before[[0, 2]], atol=1e-4)  # only camera y: robot z
    top = user.truth_at(tl.release_raised)
    assert top.hand_above_head


def test_rollout_matches_the_offline_plan():
    for task in (SINGLE, DUAL):
        for seed in range(3):
            user = syn.SyntheticUser(task, "practised", seed)
            run = offline.rollout(user)
            plan = corrected_sample(task, "practised", np.random.default_rng(seed))
            # Both reconnect every arm at one I_con, the closer arm's: the plan by the FSM's own rule. When the arms
            # end about as close to their lines the tracked hands may tip the choice the other way.
            nearest = {a: nearest_after(p.original, p.modified[-1], p.cut) for a, p in plan.items()}
            shared = shared_connect(nearest)
            for arm in task.arms:
                got, want = run.samples[arm.arm], plan[arm.arm]
                assert want.connect == shared
                assert abs(got.cut - want.cut) <= 1
                assert min(abs(got.connect - index) for index, _ in nearest.values()) <= 2
                rejoined = np.vstack([want.original[: want.cut + 1], want.modified, want.original[got.connect :]])
                assert got.length == pytest.approx(path_length(rejoined), rel=0.06)
                assert np.linalg.norm(got.modified[-1] - want.modified[-1]) < 0.02


def test_deterministic_given_seed_and_inputs():
    def frames(seed):
        user = syn.SyntheticUser("dual", "intermediate", seed)
        return [(tk.frame, tk.events) for tk in offline.simulate(user, t_end=12.0)]

    a, b, c = frames(9), frames(9), frames(10)
    assert a == b
    assert a != c


def test_frame_at_has_no_side_effects_and_step_counts_frames():
    user = syn.SyntheticUser("single", "practised", 0)
    user.decide(0.5)
    f1, f2 = user.frame_at(1.0), user.frame_at(1.0)
    assert f1 == f2 and f1.frame == 0
    s1 = user.step(1.0)
    s2 = user.step(1.1)
    assert (s1.frame, s2.frame) == (1, 2)
    assert s1.joints == f1.joints  # same noise for the same time
    assert set(REQUIRED) <= set(s1.joints)
    assert s1.source == "synthetic"
    with pytest.raises(ValueError, match="backwards"):
        user.step(1.05)


def test_tracking_noise_is_small_and_seeded():
    user = syn.SyntheticUser("single", "first_time", 0)
    truth = user.truth_at(3.0)
    frame = user.frame_at(3.0)
    err = [np.linalg.norm(joint(frame, k) - p) for k, p in truth.joints.items()]
    assert 0 < np.median(err) < 4 * user.skill.noise_m


def test_new_trial_watches_again():
    user = syn.SyntheticUser("single", "practised", 0)
    list(offline.simulate(user))
    assert user.phase == "done"
    lead = user.timing.lead_m
    user.new_trial()
    assert user.phase == "watching" and user.timeline is None and user.trial == 1
    assert user.timing.lead_m != lead
    run = offline.rollout(user)
    assert run.samples["arm1"].cut > 0
