"""AL and HGAL: rewards improve, the single task is solved, seeds reproduce, batched = plain loop; HGAL starts
from the REPS-weighted, time-aligned samples."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning import reps
from wamrt.learning.al import ALConfig, _cholesky, al, al_reference, hgal, hgal_init
from wamrt.learning.batch import params_of, task_model
from wamrt.learning.experiments import synthetic_samples, user_samples
from wamrt.learning.hgl import hgl, merge
from wamrt.sample import Sample
from wamrt.task import DUAL, SINGLE


def test_al_improves_and_solves_the_single_task():
    res = al(SINGLE, ALConfig(rollouts=20, updates=40), rng=0, sims=8)
    assert res.curve.shape == (8, 41) and res.rollout_reward.shape == (8, 40)
    assert np.all(res.curve[:, 0] == pytest.approx(-2.08, abs=1e-3))  # the straight line knocks both
    assert np.all(res.rollout_reward[:, -5:].mean(axis=1) > res.rollout_reward[:, :5].mean(axis=1))
    assert res.success.all()
    assert np.all(res.reward > -0.1)
    path = res.trajectories(SINGLE)["arm1"]
    assert path.shape == (8, 100, 2)
    assert np.abs(path[:, -1] - [0.5, -0.4]).max() < 1e-4  # pinned end: the path still reaches B1


def test_same_seed_same_result():
    cfg = ALConfig(rollouts=10, updates=5)
    a, b = al(DUAL, cfg, rng=3, sims=3), al(DUAL, cfg, rng=3, sims=3)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.curve, b.curve)
    c = al(DUAL, cfg, rng=4, sims=3)
    assert not np.array_equal(a.mean, c.mean)


def test_batched_equals_the_plain_loop():
    cfg = ALConfig(rollouts=12, updates=6, dtype="float64")
    fast = al(SINGLE, cfg, rng=11, sims=1)
    slow = al_reference(SINGLE, cfg, rng=11)
    np.testing.assert_allclose(fast.curve, slow.curve, atol=1e-9)
    np.testing.assert_allclose(fast.mean, slow.mean, atol=1e-7)
    np.testing.assert_allclose(fast.cov, slow.cov, atol=1e-9)


def test_hgal_starts_from_hgl_with_the_users_spread():
    samples = synthetic_samples(SINGLE, 6, np.random.default_rng(2))
    first = hgl(samples, SINGLE)
    _, cov = hgal_init(SINGLE, samples, first)
    assert np.all(np.linalg.eigvalsh(cov) >= 0.01**2 - 1e-12)
    assert np.sqrt(np.diag(cov)).max() > 0.02  # the samples' spread, above the floor
    h, res = hgal(SINGLE, samples, ALConfig(rollouts=10, updates=15), rng=0, sims=4)
    assert h.success
    assert res.curve[0, 0] == pytest.approx(h.reward, abs=0.01)  # the DMP fit of the HGL path
    np.testing.assert_allclose(res.curve[:, 0], res.curve[0, 0])
    assert res.success.all()


def test_hgal_init_is_the_weighted_covariance_of_the_aligned_samples():
    samples = user_samples(SINGLE, 5, np.random.default_rng(0))
    first = hgl(samples, SINGLE)
    cfg = ALConfig(floor=0.0, unbiased=False)
    mean, cov = hgal_init(SINGLE, samples, first, cfg)
    model = task_model(SINGLE)
    cut, con = first.cut_min["arm1"], first.con_max["arm1"]
    # by hand: eq. 4 with each sample's *aligned* segment, fitted, then the REPS-weighted ML covariance
    theta = np.stack(
        [
            params_of(model, {"arm1": merge(s.original, first.aligned["arm1"][k], cut, con)})
            for k, s in enumerate(samples)
        ]
    )
    centre = first.weights @ theta
    by_hand = (first.weights[:, None] * (theta - centre)).T @ (theta - centre)
    np.testing.assert_allclose(cov, by_hand + 1e-10 * np.eye(model.dim), atol=1e-12)
    np.testing.assert_allclose(mean, centre, atol=1e-9)  # the HGL trajectory's fit = the weighted mean
    np.testing.assert_allclose(mean, params_of(model, first.trajectories), atol=1e-12)
    # not the old unweighted spread of the raw (non-aligned, index-resampled) samples
    raw = np.cov(np.stack([params_of(model, {"arm1": s.points}) for s in samples]), rowvar=False)
    assert np.trace(cov) < 0.5 * np.trace(raw)  # (this user: about 3× smaller)
    # the unbiased normaliser and the floor, as in AL's updates
    _, unbiased = hgal_init(SINGLE, samples, first, ALConfig(floor=0.0, unbiased=True))
    np.testing.assert_allclose(
        unbiased - 1e-10 * np.eye(model.dim), by_hand / (1 - (first.weights**2).sum()), atol=1e-12
    )
    _, floored = hgal_init(SINGLE, samples, first, ALConfig(floor=0.01, unbiased=False))
    np.testing.assert_allclose(floored, cov + 0.01**2 * np.eye(model.dim), atol=1e-15)


def test_a_sample_that_knocks_a_bottle_barely_widens_hgals_start():
    good = user_samples(SINGLE, 4, np.random.default_rng(3))
    original = good[0].original
    # a detour too small: it knocks both bottles; its window lies inside the others' so the HGL window stays
    lo, hi = max(s.cut for s in good), min(s.connect for s in good)
    bad = Sample.from_correction(original, lo, original[lo : hi + 1] + [0.02, 0.0], hi)
    samples = [*good, bad]
    first = hgl(samples, SINGLE)
    assert first.weights[-1] < 1e-4 and first.sample_rewards[-1] < -2
    _, cov = hgal_init(SINGLE, samples, first, ALConfig(floor=0.0, unbiased=False))
    model = task_model(SINGLE)
    cut, con = first.cut_min["arm1"], first.con_max["arm1"]
    theta = np.stack(
        [params_of(model, {"arm1": merge(s.original, first.aligned["arm1"][k], cut, con)}) for k, s in enumerate(good)]
    )
    p = first.weights[:-1] / first.weights[:-1].sum()  # the good samples alone, with their weights
    _, without = reps.weighted_ml(theta, p, unbiased=False)
    np.testing.assert_allclose(np.trace(cov), np.trace(without), rtol=0.01)
    unweighted = np.cov(np.stack([params_of(model, {"arm1": s.points}) for s in samples]), rowvar=False)
    assert np.trace(unweighted) > 2 * np.trace(cov)  # the old start counted it in full


def test_hgal_from_one_sample_explores_with_sigma0():
    one = synthetic_samples(SINGLE, 1, np.random.default_rng(4))
    first = hgl(one, SINGLE)
    cfg = ALConfig(floor=0.0, unbiased=False, sigma0=0.03)
    mean, cov = hgal_init(SINGLE, one, first, cfg)
    model = task_model(SINGLE)
    np.testing.assert_allclose(cov, (0.03**2 + 1e-10) * np.eye(model.dim), atol=1e-15)  # AL's own exploration
    np.testing.assert_allclose(mean, params_of(model, {"arm1": one[0].points}), atol=1e-9)
    _, res = hgal(SINGLE, one, ALConfig(rollouts=8, updates=3, floor=0.0, unbiased=False, sigma0=0.03), rng=0, sims=2)
    assert not np.allclose(res.mean[0], mean)  # it moved: there was exploration
    assert reps.regularise(np.zeros((2, 2)), 0.0)[0, 0] == pytest.approx(1e-10)  # the only addition without a floor


def test_a_collapsed_covariance_gets_an_eigen_factor_and_only_it():
    """A batch where one Σ is not positive definite: that one is factored by its clipped eigen-decomposition, the
    others keep their Cholesky factor (one bad simulation must not change how the others sample)."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 6, 6))
    cov = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(6)
    v = rng.normal(size=6)
    cov[1] = np.outer(v, v) - 1e-9 * np.eye(6)  # rank one, slightly indefinite: Cholesky fails
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(cov[1])
    factor = _cholesky(cov)
    for i in (0, 2):
        np.testing.assert_array_equal(factor[i], np.linalg.cholesky(cov[i]))
    w, vec = np.linalg.eigh(cov[1])
    clipped = (vec * np.maximum(w, 1e-12)) @ vec.T
    np.testing.assert_allclose(factor[1] @ factor[1].T, clipped, atol=1e-12)


def test_few_rollouts_keep_the_covariance_positive_definite(monkeypatch):
    """With K < 2D rollouts Σ is rank-deficient but for its jitter; its weighted ML product is taken in float64
    so that Σ stays positive definite and Cholesky needs no eigen fallback (in float32 up to 40 % of the paper
    variant's updates needed one)."""
    calls = []
    eigh = np.linalg.eigh
    monkeypatch.setattr(np.linalg, "eigh", lambda a: calls.append(a.shape) or eigh(a))
    config = ALConfig(rollouts=10, updates=40, sigma0=0.02, epsilon=1.0, floor=0.0, unbiased=False)
    res = al(SINGLE, config, 3, sims=6)
    assert np.isfinite(res.curve).all()
    assert calls == []
