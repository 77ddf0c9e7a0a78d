"""Experiment functions: the synthetic user, Tables 2 and 3 on a tiny workload, independent of workers; Table 3's
design (the sweep is over HGL rollouts from a novice, AL fixed at 100 updates × 20 rollouts)."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from wamrt.learning import experiments
from wamrt.learning.al import ALConfig
from wamrt.learning.experiments import (
    PAPER_TABLE3,
    PAPER_TRIALS,
    al_success_table,
    familiarity_curve,
    hgal_rollouts_table,
    hgal_success_table,
    paper_tables_plans,
    run_plans,
    synthetic_samples,
    user_samples,
)
from wamrt.learning.variants import PAPER, WAMRT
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
    h1 = hgal_rollouts_table("dual", (5,), sims=3, updates=3, seed=1, trials=3, config=cfg, workers=1)
    h2 = hgal_rollouts_table("dual", (5,), sims=3, updates=3, seed=1, trials=3, config=cfg, workers=2)
    assert h1["rows"][0]["reward"] == h2["rows"][0]["reward"]
    assert h1["hgl_reward"] == h2["hgl_reward"]
    assert 0 <= h1["rows"][0]["success"] <= 100


def test_table3_sweeps_hgl_rollouts_with_al_fixed(monkeypatch: pytest.MonkeyPatch):
    # the paper's design and numbers are the defaults
    defaults = {k: v.default for k, v in inspect.signature(hgal_success_table).parameters.items()}
    assert defaults["trials"] == PAPER_TRIALS == (1, 5, 10, 15, 20)
    assert (defaults["rollouts"], defaults["updates"]) == (20, 100)
    assert PAPER_TABLE3 == {"single": (98.8, 100, 100, 100, 100), "dual": (49.9, 84, 90, 92, 96)}
    # a small run: the same design scaled down by parameters (AL 3 updates x 4 rollouts, N = 1 and 3)
    calls: list[tuple[int, list[float], int]] = []
    real_user, real_al = experiments.user_samples, experiments.al
    al_calls: list[tuple[int, int, int]] = []

    def user(task, n, rng, familiarity=1.0):
        calls.append((n, list(familiarity), rng.bit_generator.state["state"]["state"]))  # the seed, not consumed
        return real_user(task, n, rng, familiarity)

    def spy_al(task, config, rng=None, sims=1, mean=None, cov=None):
        al_calls.append((config.rollouts, config.updates, sims))
        assert mean is not None and cov is not None  # HGAL: AL from HGL's result
        return real_al(task, config, rng, sims, mean, cov)

    monkeypatch.setattr(experiments, "user_samples", user)
    monkeypatch.setattr(experiments, "al", spy_al)
    doc = hgal_success_table("single", trials=(1, 3), sims=2, updates=3, rollouts=4, seed=0, variant=PAPER)
    assert [r["trials"] for r in doc["rows"]] == [1, 3]  # one row per N = HGL rollouts
    assert all(r["rollouts"] == 4 for r in doc["rows"]) and doc["updates"] == 3  # AL the same in every row
    assert al_calls == [(4, 3, 2), (4, 3, 2)]
    # one novice user per simulation, drawn once for the largest N: the N = 1 sample is the first of the N = 3
    # ones (the same users at every N; HGL is still run per N)
    assert [n for n, _, _ in calls] == [3, 3]
    assert all(f == familiarity_curve(n) for n, f, _ in calls)  # Table 1's novice, from the first trial
    assert calls[0][2] != calls[1][2]
    assert doc["variant"] == "paper" and doc["variant_settings"]["floor"] == 0.0
    assert doc["paper"] == {1: 98.8} and doc["rows"][0]["paper"] == 98.8 and doc["rows"][1]["paper"] is None
    for r in doc["rows"]:
        assert 0 <= r["success"] <= 100 and 0 <= r["hgl_success"] <= 100


def test_table3_same_users_in_both_variants(monkeypatch: pytest.MonkeyPatch):
    seen: list[int] = []
    real_user = experiments.user_samples

    def user(task, n, rng, familiarity=1.0):
        seen.append(rng.bit_generator.state["state"]["state"])
        return real_user(task, n, rng, familiarity)

    monkeypatch.setattr(experiments, "user_samples", user)
    a = hgal_success_table("single", trials=(2,), sims=2, updates=2, rollouts=3, seed=4, variant=PAPER)
    b = hgal_success_table("single", trials=(2,), sims=2, updates=2, rollouts=3, seed=4, variant=WAMRT)
    assert seen[:2] == seen[2:] and seen[0] != seen[1]
    assert (a["variant"], b["variant"]) == ("paper", "wamrt")
    assert (a["config"]["floor"], b["config"]["floor"]) == (0.0, 0.01)


def _numbers(doc):
    keys = ("success", "reward", "reward_best", "hgl_success", "hgl_reward")
    return [tuple(r.get(k) for k in keys) for r in doc["rows"]]


def test_fixed_shares_give_the_same_numbers_for_any_number_of_workers(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(experiments, "SHARE", 2)  # 5 simulations: shares of 2, 2 and 1 (built in this process)
    assert experiments._shares(5) == [(0, 2), (2, 4), (4, 5)]
    plans = {w: paper_tables_plans(PAPER, 5, ("single",), 3, 2, (4, 9), (1, 2)) for w in (1, 2)}
    assert [len(p.jobs) for p in plans[1]] == [6, 3]  # Table 2: 2 rows x 3 shares; Table 3: 3 shares
    seeds = [j["seed"] for j in plans[1][0].jobs]
    assert len({(tuple(s.entropy), s.spawn_key) for s in seeds}) == len(seeds)  # each share its own SeedSequence child
    one, two = run_plans(plans[1], 1), run_plans(plans[2], 2)
    assert [_numbers(d) for d in one] == [_numbers(d) for d in two]
    assert all(r["shares"] == 3 for d in one for r in d["rows"])
    # the public tables run the same plans
    t2 = al_success_table("single", (4, 9), sims=5, updates=2, seed=3, variant=PAPER, workers=2)
    assert _numbers(t2) == _numbers(one[0])


def test_table3_users_are_prefixes_of_one_run():
    # Table 3 draws each user once for the largest N and takes the first N trials: the same as drawing N
    seed = np.random.SeedSequence([0, 34, 1]).spawn(1)[0]
    five = user_samples(SINGLE, 5, np.random.default_rng(seed), familiarity_curve(5))
    two = user_samples(SINGLE, 2, np.random.default_rng(seed), familiarity_curve(2))
    for a, b in zip(five[:2], two, strict=True):
        np.testing.assert_array_equal(a.points, b.points)
