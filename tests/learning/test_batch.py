"""Parameter vectors → rollouts → eq. 5, batched: equal to the readable functions."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning.batch import (
    evaluate_params,
    evaluate_rows,
    initial_mean,
    kernel_paths,
    standard_normal,
    task_model,
    trajectories,
)
from wamrt.learning.normals import standard_normal_f32
from wamrt.learning.reward import bottles_knocked, evaluate, path_length
from wamrt.task import DUAL, SINGLE

ENGINES = ["numpy", "numba"]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=["single", "dual"])
def test_batched_rewards_equal_the_reference(task, engine):
    model = task_model(task)
    rng = np.random.default_rng(5)
    theta = initial_mean(model)[:, None] + rng.normal(0, 0.06, (model.dim, 700))
    ref = evaluate(task, trajectories(model, theta.T))
    rewards, knocked = evaluate_params(model, theta, chunk=256, engine=engine)
    np.testing.assert_allclose(rewards, ref.reward, atol=1e-12)
    np.testing.assert_array_equal(knocked, ref.knocked)
    r32, k32 = evaluate_params(model, theta.astype(np.float32), engine=engine)
    assert np.mean(k32 == ref.knocked) > 0.995
    np.testing.assert_allclose(r32[k32 == ref.knocked], ref.reward[k32 == ref.knocked], atol=1e-5)
    assert len(np.unique(ref.knocked)) > 1


def test_initial_mean_is_the_straight_line():
    model = task_model(SINGLE)
    path = trajectories(model, initial_mean(model))["arm1"]
    np.testing.assert_allclose(path[:, 0], 0.5, atol=1e-9)
    np.testing.assert_allclose(path[[0, -1], 1], [0.4, -0.4], atol=1e-4)
    assert evaluate_params(model, initial_mean(model)[:, None])[1][0] == 2


def test_float32_normals_are_the_inverse_cdf_ones():
    a = standard_normal(np.random.default_rng(1), (4, 50_001), np.float32)
    b = standard_normal(np.random.default_rng(1), (4, 50_001), np.float32)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, standard_normal_f32(np.random.default_rng(1), (4, 50_001)))
    assert a.dtype == np.float32 and a.shape == (4, 50_001)
    assert abs(a.mean()) < 0.01 and abs(a.std() - 1) < 0.01
    assert abs((a > 1.96).mean() - 0.025) < 0.002


def _reference_on(model, paths):
    """Eq. 5 by the readable functions on given vertices (M, C, T), relative to model.origins."""
    task = model.task
    length = sum(
        path_length(paths[:, 2 * i : 2 * i + 2].transpose(0, 2, 1).astype(float)) for i in range(len(task.arms))
    )
    hits = sum(
        bottles_knocked(
            paths[:, 2 * i : 2 * i + 2].transpose(0, 2, 1).astype(float), model.shifted[i, :n], task.clearance
        )
        for i, n in enumerate(model.n_bottles)
    )
    return task.scale * (-task.alpha * length - hits), task.scale * hits


def _near_ties(model, dtype, n=400):
    """Parameter rows whose rollouts pass within rounding of a bottle's clearance: a sideways shift of a detour
    found by bisection on the flip of the bottle count, then tiny steps around it."""
    rng = np.random.default_rng(11)
    base = initial_mean(model) + rng.normal(0, 0.02, model.dim)
    side = np.zeros(model.dim)
    side[: model.n_params] = 1.0  # every x parameter of arm 1: the path moves sideways
    lo, hi = 0.0, 0.3  # knocks at 0 (the straight line), clear at 0.3

    def knocked(s: float) -> float:
        return evaluate_rows(model, (base + s * side)[None].astype(dtype), engine="numba")[1][0]

    k_lo = knocked(lo)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if knocked(mid) == k_lo else (lo, mid)
    steps = hi + np.linspace(-200, 200, n) * float(np.finfo(dtype).eps) * max(hi, 1e-3)
    return (base[None] + steps[:, None] * side[None]).astype(dtype)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=["single", "dual"])
def test_compiled_kernel_is_exact_on_its_vertices(task, dtype):
    model = task_model(task)
    rng = np.random.default_rng(3)
    random_rows = (initial_mean(model)[None] + rng.normal(0, 0.06, (500, model.dim))).astype(dtype)
    for rows in (random_rows, _near_ties(model, dtype)):
        rewards, knocked = evaluate_rows(model, rows, engine="numba")
        ref_reward, ref_knocked = _reference_on(model, kernel_paths(model, rows))
        np.testing.assert_array_equal(knocked, ref_knocked)  # the bottle test: exact, near ties included
        np.testing.assert_allclose(rewards, ref_reward, atol=1e-5 if dtype == np.float32 else 1e-12)
    assert len(np.unique(knocked)) > 1  # the near ties go both ways
    # the numpy path on its own vertices is exact too; the two differ only where rounding moves a vertex
    _, k_np = evaluate_params(model, random_rows.T, engine="numpy")
    assert np.mean(k_np == evaluate_rows(model, random_rows, engine="numba")[1]) > 0.995


def test_layouts_and_engines_agree():
    model = task_model(DUAL)
    rng = np.random.default_rng(8)
    cube = (initial_mean(model)[None, :, None] + rng.normal(0, 0.05, (3, model.dim, 7))).astype(np.float32)
    columns = np.ascontiguousarray(cube.transpose(1, 0, 2)).reshape(model.dim, 21)  # column s·K + k
    rows = columns.T.copy()
    for engine in ENGINES:
        a = evaluate_params(model, cube, chunk=5, engine=engine)
        b = evaluate_params(model, columns, chunk=4, engine=engine)
        c = evaluate_rows(model, rows, engine=engine)
        for x, y in ((a, b), (a, c)):
            np.testing.assert_array_equal(x[1], y[1])
            np.testing.assert_allclose(x[0], y[0], atol=1e-12)
    # a non-finite path: the compiled path hands it to the numpy one (the reference's NaN semantics)
    bad = rows[:2].copy()
    bad[0, 3] = np.nan
    np.testing.assert_array_equal(
        evaluate_rows(model, bad, engine="numba")[1], evaluate_rows(model, bad, engine="numpy")[1]
    )
