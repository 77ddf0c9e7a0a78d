"""Appendix A time alignment: recovers a known warp, keeps warps monotone, leaves the reference alone; eq. 6 as
written (per-coordinate ranges) against a hand-computed example."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from wamrt.learning.alignment import (
    _paper_maps,
    align,
    identity_params,
    normalise,
    normalise_paper,
    paper_affine,
    splines,
    warp,
)


def curve(t: np.ndarray) -> np.ndarray:
    return np.column_stack([0.5 + 0.12 * np.sin(np.pi * t) ** 2 * np.cos(3 * t), 0.4 - 0.8 * t + 0.05 * np.sin(6 * t)])


def known_warp(t: np.ndarray) -> np.ndarray:
    return t + 0.08 * np.sin(2 * np.pi * t)  # monotone: v' = 1 + 0.16π cos(2πt) > 0


@pytest.mark.parametrize("engine", ["numba", "numpy"])
@pytest.mark.parametrize("precondition", [True, False])
def test_recovers_a_known_synthetic_warp(precondition, engine):
    ref = curve(np.linspace(0, 1, 100))
    sample = curve(known_warp(np.linspace(0, 1, 80)))  # another length, the same path at another pace
    res = align([ref, sample], 0, precondition=precondition, max_iter=300 if precondition else 1500, engine=engine)
    fine = np.linspace(0, 1, 20001)
    inverse = np.interp(res.times, known_warp(fine), fine)  # sample(τ(t)) = ref(t) ⇔ τ = v⁻¹
    assert res.aligned.shape == (2, 100, 2)
    assert np.abs(res.warps[1] - inverse).max() < (0.012 if precondition else 0.02)
    unaligned = np.abs(curve(known_warp(res.times)) - ref).max()
    assert np.abs(res.aligned[1] - ref).max() < 0.15 * unaligned
    assert res.cost_after[1] < 0.01 * res.cost_before[1]
    np.testing.assert_allclose(res.aligned[0], ref, atol=1e-12)  # the reference keeps the identity warp


def test_warps_start_at_0_end_at_1_and_increase():
    rng = np.random.default_rng(0)
    ref = curve(np.linspace(0, 1, 90))
    samples = [
        curve(np.clip(known_warp(np.linspace(0, 1, n)) ** p, 0, 1)) for n, p in ((70, 1.0), (120, 1.3), (90, 0.8))
    ]
    samples = [s + rng.normal(0, 0.002, s.shape) for s in samples]
    res = align(samples, ref, 60)
    assert res.aligned.shape == (3, 60, 2)
    np.testing.assert_allclose(res.warps[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(res.warps[:, -1], 1.0, atol=1e-12)
    assert np.all(np.diff(res.warps, axis=1) > 0)
    assert np.all(res.cost_after < res.cost_before)


def test_identity_parameters_and_normalisation():
    t = np.linspace(0, 1, 101)
    tau, dtau = warp(identity_params(), t)
    assert np.abs(tau - t).max() < 1e-3 and np.abs(dtau - 1).max() < 0.05
    ref = curve(t)
    z = normalise(ref, ref)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-12)
    assert np.sqrt((z**2).sum(axis=1).mean()) == pytest.approx(1.0)


def test_eq6_as_written_against_a_hand_computed_example():
    # Reference T1: x = 1, 2, 3 (min 1, range 2); y = 10, 14, 12 (min 10, range 4).
    ref = np.array([[1.0, 10.0], [2.0, 14.0], [3.0, 12.0]])
    # Curve T2: x = 0, 4, 2 (min 0, range 4); y = 5, 6, 7 (min 5, range 2).
    curve = np.array([[0.0, 5.0], [4.0, 6.0], [2.0, 7.0]])
    # Eq. 6: p̂ = ((p − min_k)·range_1/range_k + min_k) / range_1.
    # x: ((p − 0)·2/4 + 0)/2 = p/4        → 0, 1, 0.5
    # y: ((p − 5)·4/2 + 5)/4 = (2p − 5)/4 → 5/4, 7/4, 9/4 = 1.25, 1.75, 2.25
    np.testing.assert_allclose(normalise_paper(curve, ref), [[0.0, 1.25], [1.0, 1.75], [0.5, 2.25]], atol=1e-15)
    # The reference against itself: p / range_1 → x: 0.5, 1, 1.5; y: 2.5, 3.5, 3.
    np.testing.assert_allclose(normalise_paper(ref, ref), [[0.5, 2.5], [1.0, 3.5], [1.5, 3.0]], atol=1e-15)
    # Not the isotropic form: that keeps the curve's shape ratio between x and y.
    assert not np.allclose(normalise_paper(curve, ref), normalise(curve, ref))


def test_eq6_zero_ranges_are_handled_as_documented():
    ref = np.array([[1.0, 10.0], [2.0, 14.0], [3.0, 12.0]])
    # A curve constant in y (range 0): no range to stretch, the stretched term is 0 → p̂ = min_k/range_1 = 8/4.
    flat_y = np.array([[1.0, 8.0], [2.0, 8.0], [3.0, 8.0]])
    # x as before: ((p − 1)·2/2 + 1)/2 = p/2 → 0.5, 1, 1.5
    np.testing.assert_allclose(normalise_paper(flat_y, ref), [[0.5, 2.0], [1.0, 2.0], [1.5, 2.0]], atol=1e-15)
    # A reference constant in y: nothing to align to in y, which becomes 0 for every curve (dropped).
    flat_ref = np.array([[1.0, 5.0], [2.0, 5.0], [3.0, 5.0]])
    curve = np.array([[0.0, 5.0], [4.0, 6.0], [2.0, 7.0]])
    # x: ((p − 0)·2/4 + 0)/2 = p/4 → 0, 1, 0.5; y → 0
    np.testing.assert_allclose(normalise_paper(curve, flat_ref), [[0.0, 0.0], [1.0, 0.0], [0.5, 0.0]], atol=1e-15)
    np.testing.assert_array_equal(normalise_paper(flat_ref, flat_ref)[:, 1], 0.0)
    scale, offset = paper_affine(curve, flat_ref)
    assert np.all(np.isfinite(scale)) and np.all(np.isfinite(offset)) and scale[1] == offset[1] == 0.0


def test_align_with_eq6_as_written_recovers_a_warp_of_a_rescaled_curve():
    t = np.linspace(0, 1, 100)
    ref = curve(t)
    # the same shape at another pace, stretched ×1.6 in x about its minimum: eq. 6 undoes the stretch (it keeps
    # each curve's own minimum, so it would not undo a shift)
    other = curve(known_warp(np.linspace(0, 1, 80)))
    lo = other[:, 0].min()
    other = np.column_stack([lo + 1.6 * (other[:, 0] - lo), other[:, 1]])
    np.testing.assert_allclose(
        normalise_paper(other, ref)[:, 0], normalise_paper(curve(known_warp(np.linspace(0, 1, 80))), ref)[:, 0]
    )
    res = align([ref, other], 0, normalisation="paper")
    fine = np.linspace(0, 1, 20001)
    inverse = np.interp(res.times, known_warp(fine), fine)
    assert np.abs(res.warps[1] - inverse).max() < 0.02
    assert res.cost_after[1] < 0.01 * res.cost_before[1]
    np.testing.assert_allclose(res.aligned[1, :, 0].max(), other[:, 0].max(), atol=0.01)  # in the curve's units
    with pytest.raises(ValueError, match="normalisation"):
        align([ref, other], 0, normalisation="unknown")  # type: ignore[arg-type]


def test_splines_are_scipys_not_a_knot_splines():
    rng = np.random.default_rng(4)
    curves = [rng.normal(size=(n, 3)).cumsum(axis=0) for n in (2, 3, 4, 5, 37, 150)]
    spl = splines(curves)
    t = np.linspace(0, 1, 1001)
    for k, c in enumerate(curves):
        expected = CubicSpline(np.linspace(0, 1, len(c)), c, axis=0)(t)
        np.testing.assert_allclose(spl(t[None], np.array([k]))[0], expected, atol=1e-12)


def test_compiled_and_numpy_descents_agree():
    rng = np.random.default_rng(2)
    ref = curve(np.linspace(0, 1, 90))
    samples = [
        curve(known_warp(np.linspace(0, 1, n)) ** p) + rng.normal(0, 0.002, (n, 2)) for n, p in ((70, 1.0), (120, 1.2))
    ]
    for normalisation in ("isotropic", "paper"):
        a = align([ref, *samples], 0, 60, normalisation=normalisation, engine="numba")
        b = align([ref, *samples], 0, 60, normalisation=normalisation, engine="numpy")
        np.testing.assert_allclose(a.cost_before, b.cost_before, rtol=1e-12)  # the same cost
        assert a.iterations == b.iterations
        # the same rule: the same minimum to rounding (the descents may part where a step is a near tie)
        np.testing.assert_allclose(a.cost_after, b.cost_after, rtol=1e-3, atol=1e-9)
        np.testing.assert_allclose(a.warps, b.warps, atol=2e-3)
    stopped = align([ref, *samples], 0, 60, gtol=1e-1, engine="numba")  # a loose stationarity stop ends early
    assert stopped.iterations < 300 and np.all(stopped.cost_after < stopped.cost_before[0] + 1)
    assert align([ref, *samples], 0, 60, gtol=1e-1, engine="numpy").iterations == stopped.iterations


@pytest.mark.parametrize(
    ("d", "n_gaussians", "n_eval", "penalty"),
    [(3, 7, 101, 100.0), (1, 3, 55, 1.0), (2, 12, 77, 0.01), (2, 10, 200, 0.001)],
)
def test_compiled_descent_agrees_with_numpy_in_general_shapes(d, n_gaussians, n_eval, penalty):
    """The compiled loops' general paths (d ≠ 2; J below five or not a multiple of it; an n_eval not a multiple of
    four) and, with a weak penalty λ, a warp with τ' < 0 (points of the penalty term kept), against the numpy
    reference."""
    rng = np.random.default_rng(3)

    def path(t: np.ndarray) -> np.ndarray:
        return np.column_stack([curve(t), 0.3 * np.cos(2 * t)])[:, :d]

    ref = path(np.linspace(0, 1, 90))
    samples = [
        path(known_warp(np.linspace(0, 1, n)) ** p) + rng.normal(0, 0.002, (n, d))
        for n, p in ((70, 1.0), (120, 1.3), (45, 0.7))
    ]
    kw = dict(n_gaussians=n_gaussians, n_eval=n_eval, penalty=penalty)
    a = align([ref, *samples], 0, 40, engine="numba", **kw)
    b = align([ref, *samples], 0, 40, engine="numpy", **kw)
    np.testing.assert_allclose(a.cost_before, b.cost_before, rtol=1e-12)
    assert a.iterations == b.iterations
    np.testing.assert_allclose(a.cost_after, b.cost_after, rtol=1e-3, atol=1e-9)
    np.testing.assert_allclose(a.warps, b.warps, atol=2e-3)
    if penalty <= 1e-3:  # so weak a penalty that a warp folds back (τ' < 0): the penalty term is in play
        assert warp(a.params, np.linspace(0, 1, n_eval), n_gaussians)[1].min() < 0


def test_paper_maps_of_all_curves_are_paper_affine_of_each():
    """align's eq. 6 maps for all curves at once (minima and ranges by reduceat) are paper_affine's bits."""
    rng = np.random.default_rng(5)
    ref = curve(np.linspace(0, 1, 80))
    curves = [ref, *(curve(np.linspace(0, 1, n)) + rng.normal(0, 0.01, (n, 2)) for n in (50, 90, 120))]
    curves.append(np.column_stack([np.full(40, 0.5), np.linspace(0.4, -0.4, 40)]))  # one coordinate flat
    res = align(curves, 0, 60, normalisation="paper", max_iter=0)
    starts = np.concatenate([[0], np.cumsum([len(c) for c in curves])[:-1]])
    points = np.concatenate(curves)
    low = np.minimum.reduceat(points, starts, axis=0)
    scale, offset = _paper_maps(low, np.maximum.reduceat(points, starts, axis=0) - low, np.ptp(ref, axis=0))
    for c, sc, off in zip(curves, scale, offset, strict=True):
        expected = paper_affine(c, ref)
        assert sc.tobytes() == expected[0].tobytes() and off.tobytes() == expected[1].tobytes()
    assert np.array_equal(res.warps[0], res.times)


def test_cached_constants_are_not_shared_out():
    a = identity_params()
    a[:] = 0.0  # the caller's own copy
    assert np.any(identity_params() != 0.0)
    t = np.linspace(0.0, 1.0, 33)
    c = np.column_stack([t, t * t])
    res = align([c, c[::-1].copy()], 0, 17, max_iter=3)
    res.times[:] = -1.0
    assert np.array_equal(align([c, c[::-1].copy()], 0, 17, max_iter=3).times, np.linspace(0.0, 1.0, 17))


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_curves_descent_does_not_depend_on_the_others_and_known_warps_are_kept(engine):
    """Each curve's warp is the same whatever else is aligned with it (so a warp found before can be given as
    ``known``): bit for bit in the compiled descent, to rounding in the numpy one (its matrix products over all
    curves round by their shape). A known warp is used as given: no descent for that curve."""
    rng = np.random.default_rng(8)
    ref = curve(np.linspace(0, 1, 90))
    others = [
        curve(known_warp(np.linspace(0, 1, n)) ** p) + rng.normal(0, 0.002, (n, 2))
        for n, p in ((70, 1.0), (120, 1.2), (95, 0.9))
    ]
    for normalisation in ("isotropic", "paper"):
        whole = align([ref, *others], 0, 60, normalisation=normalisation, engine=engine)
        part = align([ref, others[0], others[2]], 0, 60, normalisation=normalisation, engine=engine)
        same = np.testing.assert_array_equal if engine == "numba" else np.testing.assert_allclose
        same(part.params[1], whole.params[1])
        same(part.params[2], whole.params[3])
        known = np.full_like(whole.params, np.nan)
        known[[1, 3]] = whole.params[[1, 3]]
        again = align([ref, *others], 0, 60, normalisation=normalisation, engine=engine, known=known)
        same(again.params, whole.params)
        same(again.aligned, whole.aligned)
        odd = known.copy()
        odd[1] = identity_params()  # given: taken as it is, not descended from
        kept = align([ref, *others], 0, 60, normalisation=normalisation, engine=engine, known=odd)
        np.testing.assert_array_equal(kept.params[1], identity_params())
        same(kept.params[2], whole.params[2])
    with pytest.raises(ValueError, match="known weights of shape"):
        align([ref, *others], 0, 60, engine=engine, known=np.zeros((2, 3)))
