"""Algorithm 2 on synthetic corrections: the learned path avoids the bottles and beats the mean sample."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from wamrt.learning.experiments import synthetic_samples
from wamrt.learning.hgl import common_indices, geometric_rewards, hgl, merge
from wamrt.learning.reward import evaluate
from wamrt.sample import Sample
from wamrt.task import DUAL, SINGLE


def corrected(rng: np.random.Generator, amplitude: float, cut: int, connect: int, side: float = 1.0) -> Sample:
    """The straight line with a user's detour of *amplitude* between original[cut] and original[connect]."""
    original = SINGLE.arms[0].line()
    n = int(rng.integers(50, 80))  # the user's own pace
    s = np.linspace(0, 1, n)
    lateral = np.clip(np.minimum(s, 1 - s) / 0.15, 0, 1)
    lateral = 3 * lateral**2 - 2 * lateral**3
    y = original[cut, 1] + (original[connect, 1] - original[cut, 1]) * s
    guided = np.column_stack([0.5 + side * amplitude * lateral, y])
    noise = gaussian_filter1d(rng.normal(0, 0.004, (n, 2)), 2.0, axis=0)
    noise -= np.linspace(noise[0], noise[-1], n)
    return Sample.from_correction(original, cut, guided + noise, connect)


@pytest.fixture
def samples() -> list[Sample]:
    rng = np.random.default_rng(4)
    spec = [(0.05, 30, 86), (0.09, 36, 88), (0.11, 33, 84), (0.14, 28, 90), (0.17, 38, 92), (0.10, 31, 87)]
    return [corrected(rng, *s) for s in spec]


def test_hgl_avoids_the_bottles_and_beats_the_mean_sample(samples):
    rewards = np.array([evaluate(SINGLE, s.points).reward for s in samples])
    assert rewards[0] < -2  # the smallest detour knocks both bottles
    res = hgl(samples, SINGLE)
    path = res.trajectory
    terms = evaluate(SINGLE, path)
    assert terms.success and res.success
    assert res.reward == pytest.approx(float(terms.reward))
    assert res.reward > rewards.mean()
    assert res.reward > np.median(rewards)
    np.testing.assert_allclose(path[0], SINGLE.arms[0].start)
    np.testing.assert_allclose(path[-1], SINGLE.arms[0].end)
    assert (res.cut_min["arm1"], res.con_max["arm1"]) == (28, 92)
    assert res.weights[0] < 0.05 and res.weights.sum() == pytest.approx(1.0)
    assert res.aligned["arm1"].shape[0] == len(samples)


def test_common_indices_and_merge(samples):
    assert common_indices(samples) == (28, 92)
    original = samples[0].original
    seg = np.zeros((40, 2))
    merged = merge(original, seg, 28, 92)
    assert len(merged) == 28 + 40 + 7
    np.testing.assert_array_equal(merged[:28], original[:28])
    np.testing.assert_array_equal(merged[-7:], original[93:])


def test_hgl_dual_task_with_synthetic_users():
    for seed in range(3):
        samples = synthetic_samples(DUAL, 5, np.random.default_rng(seed))
        res = hgl(samples, DUAL)
        assert set(res.trajectories) == {"arm1", "arm2"}
        assert res.success
        assert res.reward > res.sample_rewards.mean()


def test_one_sample_is_returned_as_it_is(samples):
    res = hgl(samples[1:2], SINGLE)
    np.testing.assert_allclose(res.weights, [1.0])
    seg = samples[1].segment(res.cut_min["arm1"], res.con_max["arm1"])
    assert len(res.trajectory) == len(samples[1].points)
    np.testing.assert_allclose(res.trajectory[res.cut_min["arm1"] : res.cut_min["arm1"] + len(seg)], seg, atol=1e-12)


def test_given_rewards_replace_the_geometric_ones_and_the_default_is_unchanged(samples):
    geometric = geometric_rewards(samples, SINGLE)
    default = hgl(samples, SINGLE)
    np.testing.assert_array_equal(default.sample_rewards, geometric)
    same = hgl(samples, SINGLE, rewards=geometric)
    np.testing.assert_array_equal(same.weights, default.weights)
    np.testing.assert_array_equal(same.trajectory, default.trajectory)
    best = int(np.argmax(geometric))
    given = geometric.copy()
    given[best] -= 1.0  # the best sample knocked a bottle after all
    res = hgl(samples, SINGLE, rewards=given.tolist())
    np.testing.assert_array_equal(res.sample_rewards, given)
    assert res.weights[best] < default.weights[best] and res.reference == int(np.argmax(given)) != best


@pytest.mark.parametrize(
    ("rewards", "match"),
    [
        ([-0.1] * 5, r"one reward per sample: 6 samples, rewards of shape \(5,\)"),
        ([[-0.1] * 6], r"one reward per sample: 6 samples, rewards of shape \(1, 6\)"),
        ([-0.1, np.nan, -0.1, -0.1, np.inf, -0.1], r"must be finite \(sample 1: nan, sample 4: inf\)"),
        (["a"] * 6, "not numbers"),
    ],
)
def test_given_rewards_of_the_wrong_length_or_not_finite_are_refused(samples, rewards, match):
    with pytest.raises(ValueError, match=match):
        hgl(samples, SINGLE, rewards=rewards)


@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=["single", "dual"])
def test_hgal_init_is_the_per_sample_fit_bit_for_bit(task):
    """hgal_init's batched merge-and-fit gives the bits of merging and fitting each sample on its own."""
    from wamrt.learning.al import ALConfig, hgal_init
    from wamrt.learning.batch import params_of, task_model
    from wamrt.learning.reps import regularise, weighted_ml

    samples = synthetic_samples(task, 6, np.random.default_rng(3))
    res = hgl(samples, task)
    config = ALConfig()
    model = task_model(task, config.dmp)
    arms = [a.arm for a in task.arms]
    merged = {
        arm: [
            merge(s.arm(arm).original, res.aligned[arm][k], res.cut_min[arm], res.con_max[arm])
            for k, s in enumerate(samples)
        ]
        for arm in arms
    }
    fitted = np.stack([params_of(model, {arm: merged[arm][k] for arm in arms}) for k in range(len(samples))])
    cov = regularise(weighted_ml(fitted, res.weights, config.unbiased)[1], config.floor)
    mean, got = hgal_init(task, samples, res, config)
    assert mean.tobytes() == params_of(model, res.trajectories).tobytes()
    assert got.tobytes() == cov.tobytes()


@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=["single", "dual"])
def test_hgl_on_growing_prefixes_with_a_memo_gives_the_same_results(task):
    """Table 3's use: HGL on the first n of the same samples for growing n, with one memo of the warps, gives
    exactly what HGL without it gives; the memo holds a warp per segment aligned."""
    from wamrt.learning.experiments import familiarity_curve, user_samples

    samples = user_samples(task, 12, np.random.default_rng(5), familiarity_curve(12))
    memo: dict = {}
    for n in (1, 4, 8, 12):
        for reference in (0, None):
            plain = hgl(samples[:n], task, reference=reference, normalisation="paper")
            fast = hgl(samples[:n], task, reference=reference, normalisation="paper", memo=memo)
            assert fast.reference == plain.reference and fast.success == plain.success
            np.testing.assert_array_equal(fast.weights, plain.weights)
            for arm in plain.trajectories:
                np.testing.assert_array_equal(fast.trajectories[arm], plain.trajectories[arm])
                np.testing.assert_array_equal(fast.aligned[arm], plain.aligned[arm])
    assert len(memo) >= 12 * len(task.arms)
