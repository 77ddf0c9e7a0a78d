"""AL and HGAL: rewards improve, the single task is solved, seeds reproduce, batched = plain loop."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning.al import ALConfig, al, al_reference, hgal, hgal_init
from wamrt.learning.experiments import synthetic_samples
from wamrt.learning.hgl import hgl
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
