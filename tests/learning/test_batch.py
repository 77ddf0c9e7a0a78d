"""Parameter vectors → rollouts → eq. 5, batched: equal to the readable functions."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.learning.batch import evaluate_params, initial_mean, standard_normal, task_model, trajectories
from wamrt.learning.reward import evaluate
from wamrt.task import DUAL, SINGLE


@pytest.mark.parametrize("task", [SINGLE, DUAL], ids=["single", "dual"])
def test_batched_rewards_equal_the_reference(task):
    model = task_model(task)
    rng = np.random.default_rng(5)
    theta = initial_mean(model)[:, None] + rng.normal(0, 0.06, (model.dim, 700))
    ref = evaluate(task, trajectories(model, theta.T))
    rewards, knocked = evaluate_params(model, theta, chunk=256)
    np.testing.assert_allclose(rewards, ref.reward, atol=1e-12)
    np.testing.assert_array_equal(knocked, ref.knocked)
    r32, k32 = evaluate_params(model, theta.astype(np.float32))
    assert np.mean(k32 == ref.knocked) > 0.995
    np.testing.assert_allclose(r32[k32 == ref.knocked], ref.reward[k32 == ref.knocked], atol=1e-5)
    assert len(np.unique(ref.knocked)) > 1


def test_initial_mean_is_the_straight_line():
    model = task_model(SINGLE)
    path = trajectories(model, initial_mean(model))["arm1"]
    np.testing.assert_allclose(path[:, 0], 0.5, atol=1e-9)
    np.testing.assert_allclose(path[[0, -1], 1], [0.4, -0.4], atol=1e-4)
    assert evaluate_params(model, initial_mean(model)[:, None])[1][0] == 2


def test_box_muller_normals():
    a = standard_normal(np.random.default_rng(1), (4, 50_001), np.float32)
    b = standard_normal(np.random.default_rng(1), (4, 50_001), np.float32)
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.float32 and a.shape == (4, 50_001)
    assert abs(a.mean()) < 0.01 and abs(a.std() - 1) < 0.01
    assert abs((a > 1.96).mean() - 0.025) < 0.002
