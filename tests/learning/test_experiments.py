"""Experiment functions: the synthetic user, Tables 2 and 3 on a tiny workload, independent of workers."""

from __future__ import annotations

import numpy as np

from wamrt.learning.al import ALConfig
from wamrt.learning.experiments import al_success_table, hgal_success_table, synthetic_samples
from wamrt.task import DUAL, SINGLE


def test_synthetic_user_corrects_around_the_bottles():
    samples = synthetic_samples(SINGLE, 20, np.random.default_rng(0), side=1.0)
    for s in samples:
        assert 28 <= s.cut <= 38 and 84 <= s.connect <= 92  # before C1 and after D1
        np.testing.assert_allclose(s.guided[0], s.original[s.cut])
        assert s.guided[:, 0].max() > 0.54  # to the chosen side
    dual = synthetic_samples(DUAL, 3, np.random.default_rng(1))
    for s in dual:
        a1, a2 = s.arm("arm1"), s.arm("arm2")
        assert a1.cut == a2.cut and a1.connect == a2.connect
        assert np.sign(a1.guided[:, 0].mean() - 0.5) == -np.sign(a2.guided[:, 0].mean() - 0.5)  # mirrored frame


def test_tables_are_reproducible_and_independent_of_workers():
    cfg = ALConfig()
    one = al_success_table("single", (5, 10), sims=3, updates=4, seed=1, config=cfg)
    again = al_success_table(SINGLE, (5, 10), sims=3, updates=4, seed=1, config=cfg)
    assert [r["reward"] for r in one["rows"]] == [r["reward"] for r in again["rows"]]
    assert one["paper"] == {5: 24, 10: 34}
    h1 = hgal_success_table("dual", (5,), sims=3, updates=3, seed=1, trials=3, config=cfg, workers=1)
    h2 = hgal_success_table("dual", (5,), sims=3, updates=3, seed=1, trials=3, config=cfg, workers=2)
    assert h1["rows"][0]["reward"] == h2["rows"][0]["reward"]
    assert h1["hgl_reward"] == h2["hgl_reward"]
    assert 0 <= h1["rows"][0]["success"] <= 100
