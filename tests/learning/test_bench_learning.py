"""The learning benchmark on a tiny workload: it runs, prints its figures and writes its JSON (no timing asserted)."""

from __future__ import annotations

import json

from wamrt.bench.learning import main, run


def test_learning_bench_writes_json(tmp_path, capsys):
    out = tmp_path / "learning.json"
    doc = run(
        out=str(out),
        sims=2,
        workers=1,
        variants=("paper",),
        updates=2,
        rollouts=(5,),
        trials=(1, 2),
        eval_columns=300,
        eval_seconds=0.01,
        repeats=2,
        ratio_sims=1,
        ratio_rollouts=4,
        ratio_updates=2,
    )
    saved = json.loads(out.read_text())
    assert saved["benchmark"] == "learning" and saved["host"]["cpu_model"]
    rates = saved["rollout_evaluations_per_s"]
    assert set(rates) == {"single", "dual"}
    assert all(len(r["one_process"]) == 2 and r["one_process_median"] > 0 for r in rates.values())
    assert set(saved["tables"]) == {"paper"} and saved["tables"]["paper"]["wall_median_s"] > 0
    docs = saved["table_docs"]["paper"]
    assert [(d["table"], d["task"]) for d in docs] == [(2, "single"), (2, "dual"), (3, "single"), (3, "dual")]
    assert [r["trials"] for r in docs[2]["rows"]] == [1, 2]
    assert all(r["speedup"] > 0 for r in doc["al_vs_plain_loop"].values())
    printed = capsys.readouterr().out
    assert "rollout evaluations" in printed and "Tables 2 + 3" in printed and "plain loop" in printed


def test_count_is_the_simulations(tmp_path, monkeypatch):
    import wamrt.bench.learning as bench

    seen = {}

    def fake_run(out, sims, **kwargs):
        seen.update(sims=sims, **kwargs)
        return {"targets": {"rollout_evaluations_met": True, "tables_met": {"paper": True}}}

    monkeypatch.setattr(bench, "run", fake_run)
    assert main(count=3, out=str(tmp_path / "x.json"), seconds=0.5) == 0
    assert seen["sims"] == 3 and seen["eval_seconds"] == 0.5
