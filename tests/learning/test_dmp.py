"""DMPs: the linear rollout map equals step-by-step integration; fitting reproduces a demonstration."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning.dmp import DMP, fit, fit_paths, integrate, resample, resample_many, rollout, rollout_map, weights

Y0, G = np.array([0.5, 0.4]), np.array([0.5, -0.4])


def min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@pytest.mark.parametrize("pin_end", [True, False])
def test_linear_map_equals_step_by_step_integration(pin_end):
    dmp = DMP(n_basis=12, pin_end=pin_end)
    rmap = rollout_map(dmp)
    theta = np.random.default_rng(0).normal(0, 0.1, (5, 2, dmp.n_params))
    fast = rollout(rmap, Y0, G, theta)  # (5, T, 2): one matmul
    raw = weights(rmap, theta)  # (5, 2, n_basis)
    slow = np.stack([integrate(dmp, Y0[j], G[j], raw[:, j]) for j in range(2)], axis=-1)
    assert fast.shape == (5, dmp.n_points, 2)
    np.testing.assert_allclose(fast, slow, atol=1e-12)
    assert np.abs(fast - rmap.base(Y0, G)).max() > 0.01  # the weights do move the path


def test_unforced_response_and_unit_parameters():
    dmp = DMP()
    rmap = rollout_map(dmp)
    assert rmap.h[0] == 1.0 and abs(rmap.h[-1]) < 1e-3 and np.all(np.diff(rmap.h) <= 1e-12)
    np.testing.assert_allclose(np.abs(rmap.basis).max(axis=0), 1.0)  # one parameter unit = 1 m peak
    assert rmap.basis.shape == (dmp.n_points, dmp.n_basis - 2)


def test_pinned_end_state():
    dmp = DMP()
    rmap = rollout_map(dmp)
    theta = np.random.default_rng(1).normal(0, 0.2, (8, 2, dmp.n_params))
    raw = weights(rmap, theta)
    y, v = integrate(dmp, Y0[0], G[0], raw[:, 0], velocity=True)
    y0, v0 = integrate(dmp, Y0[0], G[0], np.zeros(dmp.n_basis), velocity=True)
    np.testing.assert_allclose(y[:, -1], y0[-1], atol=1e-12)
    np.testing.assert_allclose(v[:, -1], v0[-1], atol=1e-12)
    assert abs(y0[-1] - G[0]) < 1e-4


def test_fit_reproduces_a_demonstration():
    dmp = DMP()
    rmap = rollout_map(dmp)
    s = np.linspace(0, 1, dmp.n_points)
    along = min_jerk(s)
    demo = np.column_stack([0.5 + 0.12 * np.sin(np.pi * along) ** 2, 0.4 - 0.8 * along])
    theta = fit(rmap, demo)
    again = rollout(rmap, demo[0], demo[-1], theta)
    assert np.abs(again - demo).max() < 2e-3
    # a demonstration of another length is resampled in time first
    long = resample(demo, 157)
    np.testing.assert_allclose(fit(rmap, long), theta, atol=2e-3)
    # batched fits
    both = fit(rmap, np.stack([demo, demo[:, ::-1]]))
    assert both.shape == (2, 2, dmp.n_params)
    np.testing.assert_allclose(both[0], theta)


def test_resample_is_np_interp_bit_for_bit():
    """The vectorised resampling gives np.interp's own bits (one call per coordinate), any lengths."""
    rng = np.random.default_rng(7)
    for n_src, n in ((1, 5), (2, 2), (4, 100), (100, 100), (137, 100), (61, 250), (250, 61)):
        traj = rng.normal(size=(n_src, 2)).cumsum(axis=0)
        expected = np.stack(
            [np.interp(np.linspace(0, 1, n), np.linspace(0, 1, n_src), traj[:, j]) for j in range(2)], axis=1
        )
        assert resample(traj, n).tobytes() == expected.tobytes()
        stack = np.stack([traj, traj[::-1]])
        assert resample_many(stack, n)[1].tobytes() == resample(traj[::-1], n).tobytes()


def test_fit_paths_is_fit_of_each_path_bit_for_bit():
    rmap = rollout_map(DMP())
    rng = np.random.default_rng(8)
    paths = [np.linspace(Y0, G, 120) + rng.normal(0, 0.01, (120, 2)) for _ in range(6)]
    for group in (paths, [*paths, paths[0][:90]]):  # one length; lengths that differ
        got = fit_paths(rmap, group, Y0, G)
        for p, row in zip(group, got, strict=True):
            assert row.tobytes() == fit(rmap, resample(p, rmap.dmp.n_points), Y0, G).reshape(-1).tobytes()
