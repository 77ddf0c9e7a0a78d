"""REPS: the dual and its root, affine invariance, KL = ε, degenerate cases, batch = scalar, weighted ML."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning.reps import (
    dual,
    dual_grad,
    effective_sample_size,
    normalise,
    regularise,
    sample_kl,
    weighted_ml,
    weights,
    weights_batch,
)


@pytest.fixture
def returns() -> np.ndarray:
    return np.random.default_rng(0).normal(-1.0, 0.3, 200)


@pytest.mark.parametrize("epsilon", [0.1, 0.5, 1.0])
def test_weights_are_invariant_under_affine_maps(returns, epsilon):
    base = weights(returns, epsilon)
    for a, b in ((3.0, -7.0), (0.01, 100.0), (250.0, 0.0)):
        other = weights(a * returns + b, epsilon)
        np.testing.assert_allclose(other.p, base.p, atol=1e-12)
        assert other.eta == pytest.approx(a * base.eta, rel=1e-8)


@pytest.mark.parametrize("epsilon", [0.05, 0.5, 1.0, 2.0])
def test_sample_kl_equals_epsilon_at_the_optimum(returns, epsilon):
    w = weights(returns, epsilon)
    assert w.p.sum() == pytest.approx(1.0)
    assert sample_kl(w.p) == pytest.approx(epsilon, abs=1e-8)
    assert w.kl == pytest.approx(epsilon, abs=1e-8)
    # and η minimises the dual: g'(η) = 0, g convex
    r, span = normalise(returns)
    eta = w.eta / span
    assert dual_grad(eta, r, epsilon) == pytest.approx(0.0, abs=1e-8)
    assert dual(eta, r, epsilon) < min(dual(1.05 * eta, r, epsilon), dual(eta / 1.05, r, epsilon))


def test_dual_grad_is_the_derivative_of_the_dual(returns):
    r, _ = normalise(returns)
    for eta in (0.05, 0.3, 2.0):
        h = 1e-6 * eta
        numeric = (dual(eta + h, r, 0.7) - dual(eta - h, r, 0.7)) / (2 * h)
        assert dual_grad(eta, r, 0.7) == pytest.approx(numeric, rel=1e-6)


def test_five_rollouts_more_concentrated_with_larger_epsilon():
    r = np.array([-2.1, -2.5, -0.3, -0.35, -1.9])
    w05, w1 = weights(r, 0.5), weights(r, 1.0)
    assert effective_sample_size(w1.p) < effective_sample_size(w05.p)
    assert np.argmax(w05.p) == 2 and w1.p[2] > w05.p[2]
    # ε ≥ log 5: no interior optimum, all weight on the best
    w = weights(r, 1.7)
    np.testing.assert_allclose(w.p, [0, 0, 1, 0, 0], atol=1e-12)


def test_ties_and_flat_returns():
    w = weights(np.full(6, -1.0), 0.5)
    np.testing.assert_allclose(w.p, np.full(6, 1 / 6))
    assert w.eta == np.inf
    tied_best = weights(np.array([-1.0, 0.0, 0.0, -2.0]), 1.0)  # ε ≥ log(4/2): the two best share
    np.testing.assert_allclose(tied_best.p, [0, 0.5, 0.5, 0], atol=1e-12)


def test_batch_solver_matches_scalar_solver():
    rng = np.random.default_rng(1)
    batch = rng.normal(0, 1, (7, 3, 40)) * rng.uniform(0.01, 10, (7, 3, 1))
    batch[0, 0] = -1.0  # flat
    batch[0, 1, :] = np.arange(40.0)  # ε below log 40: interior
    for epsilon in (0.2, 1.0, 3.0):
        got = weights_batch(batch, epsilon)
        assert got.p.shape == batch.shape and got.eta.shape == batch.shape[:-1]
        for idx in np.ndindex(batch.shape[:-1]):
            ref = weights(batch[idx], epsilon)
            np.testing.assert_allclose(got.p[idx], ref.p, atol=1e-7)


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_a_starting_eta_reaches_the_same_root(engine):
    """AL's warm start: from the previous update's η (or a useless one: NaN, ≤ 0, huge) the weights are the
    cold start's to the solver's tolerance, and KL = ε still holds."""
    rng = np.random.default_rng(6)
    batch = -rng.gamma(2.0, 0.05, (6, 200)) - (rng.random((6, 200)) < 0.3)
    cold = weights_batch(batch, 0.75, engine=engine)
    near = cold.eta * rng.uniform(0.7, 1.4, 6)
    for start in (near, np.array([np.nan, -1.0, 0.0, 1e300, np.inf, near[5]])):
        warm = weights_batch(batch, 0.75, engine=engine, start=start)
        np.testing.assert_allclose(warm.kl, 0.75, atol=1e-9)
        np.testing.assert_allclose(warm.p, cold.p, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(warm.eta, cold.eta, rtol=1e-6)


@pytest.mark.parametrize("k", [1, 2, 5, 20, 1000])
def test_compiled_weights_equal_the_numpy_path(k):
    """The compiled path (every step of weights_batch per set) against the numpy reference: ties at the top,
    flat sets, a NaN, ε above log K, warm starts good and useless."""
    pytest.importorskip("numba")
    from wamrt.learning import jit

    if jit.numba_module() is None:
        pytest.skip("numba does not run here")
    rng = np.random.default_rng(k)
    batch = -rng.gamma(2.0, 0.05, (4, 6, k)) - (rng.random((4, 6, k)) < 0.3)
    batch[0, 0] = -1.0  # flat
    batch[0, 1, : k // 2 + 1] = 0.0  # tied best
    batch[0, 2, 0] = np.nan
    for epsilon in (0.3, 1.0, np.log(k) + 0.1):
        for start in (None, np.full((4, 6), np.nan), np.abs(rng.normal(0.01, 0.02, (4, 6))), np.full((4, 6), -1.0)):
            with np.errstate(invalid="ignore"):
                ref = weights_batch(batch, epsilon, engine="numpy", start=start)
            got = weights_batch(batch, epsilon, engine="numba", start=start)
            assert got.p.shape == batch.shape and got.eta.shape == got.kl.shape == batch.shape[:-1]
            np.testing.assert_allclose(got.p, ref.p, rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(got.eta, ref.eta, rtol=1e-9)
            np.testing.assert_allclose(got.kl, ref.kl, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(got.p.sum(axis=-1), 1.0, rtol=1e-12)


def test_compiled_exp_is_within_one_ulp_and_flushes_only_below_the_normal_range():
    """The compiled loop's own exp (fdlibm's algorithm) against math.exp on z ≤ 0."""
    import math

    from wamrt.learning import jit, reps

    if jit.numba_module() is None:
        pytest.skip("numba does not run here")
    reps._compiled()
    rng = np.random.default_rng(12)
    edges = [0.0, -0.0, -1e-300, -0.5 * math.log(2), -1.5 * math.log(2), -1.0, -707.9, -708.0, -745.0, -1e12]
    z = np.concatenate([-rng.random(200_000) * 746.0, -rng.random(50_000) * 2.0, edges])
    out, scratch = np.empty_like(z), np.empty_like(z)
    reps._exp_jit(z, out, out.view(np.int64), scratch, len(z))
    ref = np.array([math.exp(x) for x in z])
    kept = out != 0
    assert np.abs(out[kept].view(np.int64) - ref[kept].view(np.int64)).max() <= 1
    assert ref[~kept].max() < 2.0**-1021 and np.all(out[z == 0] == 1.0)
    assert kept.mean() > 0.9


def test_inputs_are_not_mutated(returns):
    before = returns.copy()
    weights(returns, 0.5)
    weights_batch(returns[None], 0.5)
    np.testing.assert_array_equal(returns, before)


def test_regularise_in_place_equals_the_sum():
    cov = np.random.default_rng(3).normal(size=(3, 5, 5))
    ref = regularise(cov, 0.02)
    np.testing.assert_array_equal(ref, cov + (0.02**2 + 1e-10) * np.eye(5))
    out = np.empty_like(cov)
    assert regularise(cov, 0.02, out=out) is out
    np.testing.assert_array_equal(out, ref)
    same = cov.copy()
    regularise(same, 0.02, out=same)  # in place
    np.testing.assert_array_equal(same, ref)


def test_weighted_ml_matches_numpy():
    rng = np.random.default_rng(2)
    theta = rng.normal(size=(50, 4))
    p = rng.uniform(size=50)
    p /= p.sum()
    mean, cov = weighted_ml(theta, p)
    np.testing.assert_allclose(mean, np.average(theta, axis=0, weights=p))
    np.testing.assert_allclose(cov, np.cov(theta, rowvar=False, aweights=p), atol=1e-12)
    _, plain = weighted_ml(theta, p, unbiased=False)
    np.testing.assert_allclose(plain, np.cov(theta, rowvar=False, aweights=p, bias=True), atol=1e-12)
    # batched over a leading axis, one sample carrying all the weight → zero covariance
    one_hot = np.zeros((2, 50))
    one_hot[:, 3] = 1.0
    m2, c2 = weighted_ml(np.stack([theta, theta]), one_hot)
    np.testing.assert_allclose(m2, theta[[3, 3]])
    np.testing.assert_allclose(c2, 0.0)
    np.testing.assert_allclose(np.diag(regularise(c2[0], 0.01)), 1e-4 + 1e-10)
