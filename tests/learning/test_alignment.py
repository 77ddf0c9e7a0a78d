"""Appendix A time alignment: recovers a known warp, keeps warps monotone, leaves the reference alone."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning.alignment import align, identity_params, normalise, warp


def curve(t: np.ndarray) -> np.ndarray:
    return np.column_stack([0.5 + 0.12 * np.sin(np.pi * t) ** 2 * np.cos(3 * t), 0.4 - 0.8 * t + 0.05 * np.sin(6 * t)])


def known_warp(t: np.ndarray) -> np.ndarray:
    return t + 0.08 * np.sin(2 * np.pi * t)  # monotone: v' = 1 + 0.16π cos(2πt) > 0


@pytest.mark.parametrize("precondition", [True, False])
def test_recovers_a_known_synthetic_warp(precondition):
    ref = curve(np.linspace(0, 1, 100))
    sample = curve(known_warp(np.linspace(0, 1, 80)))  # another length, the same path at another pace
    res = align([ref, sample], 0, precondition=precondition, max_iter=300 if precondition else 1500)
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
