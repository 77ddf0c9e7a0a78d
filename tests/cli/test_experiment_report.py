"""The paper's conclusions tested on our numbers (wamrt.cli.experiment_report) and ``wamrt experiment all``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from wamrt.cli import main
from wamrt.cli.experiment_report import CLAIMS, conclusions, markdown


def _docs(al_success: list[float], al_reward: float, hgl: dict[int, float], hgal: list[tuple[int, float, float]]):
    """Minimal documents of Tables 1-3 for one variant on the dual task: hgal = (N, HGAL %, HGL %)."""
    t1 = {
        "tables": [
            {
                "variant": "paper",
                "task": "dual",
                "rows": [
                    {
                        "trials": n,
                        "hgl_reward": r,
                        "hgl_reward_median": r,
                        "success_pct": 100.0 if r > -0.5 else 0.0,
                        "paper": None,
                    }
                    for n, r in hgl.items()
                ],
            }
        ],
        "paper": {"novice_after_5": -1.127, "good_path": -0.099},
    }
    ks = [5, 20, 100, 1000][: len(al_success)]
    t2 = {
        "tables": [
            {
                "variant": "paper",
                "task": "dual",
                "updates": 100,
                "paper": {},
                "rows": [
                    {"rollouts": k, "success": s, "reward": al_reward} for k, s in zip(ks, al_success, strict=True)
                ],
            }
        ]
    }
    t3 = {
        "tables": [
            {
                "variant": "paper",
                "task": "dual",
                "updates": 100,
                "rollouts": 20,
                "paper": {},
                "rows": [
                    {
                        "trials": n,
                        "rollouts": 20,
                        "success": a,
                        "hgl_success": h,
                        "reward": -0.12 if a > 50 else -0.8,
                        "hgl_reward": -0.11 if h > 50 else -0.9,
                    }
                    for n, a, h in hgal
                ],
            }
        ]
    }
    return {"table1": t1, "table2": t2, "table3": t3}


def _verdicts(docs: dict[str, Any]) -> dict[str, bool]:
    return {v.conclusion: v.holds for v in conclusions(docs)}


def test_conclusions_hold_on_the_papers_own_pattern():
    docs = _docs(
        [4, 24, 42, 100],
        -0.5,
        {5: -1.127, 10: -0.2, 15: -0.12, 20: -0.1},
        [(1, 49.9, 0.0), (5, 84.0, 20.0), (10, 90.0, 60.0), (20, 96.0, 95.0)],
    )
    got = _verdicts(docs)
    assert got[CLAIMS["al_rises"]] and got[CLAIMS["hgl_beats_al"]] and got[CLAIMS["hgal_fewer_trials"]]
    assert got[CLAIMS["al_most_rollouts"]]  # AL: 1000 × 100 rollouts; HGAL: 10 trials + 20 × 100


def test_conclusions_that_do_not_hold_say_why():
    docs = _docs(
        [100, 100, 100, 100], -0.05, {5: -0.1, 10: -0.1, 15: -0.1, 20: -0.1}, [(1, 100.0, 100.0), (5, 100.0, 100.0)]
    )
    verdicts = {v.conclusion: v for v in conclusions(docs)}
    assert not verdicts[CLAIMS["al_rises"]].holds and "already 100 %" in verdicts[CLAIMS["al_rises"]].reason
    assert (
        not verdicts[CLAIMS["hgl_beats_al"]].holds
        and "not above AL's average" in verdicts[CLAIMS["hgl_beats_al"]].reason
    )
    assert not verdicts[CLAIMS["hgal_fewer_trials"]].holds and "same N" in verdicts[CLAIMS["hgal_fewer_trials"]].reason
    dual = verdicts[CLAIMS["dual_hgal_below_hgl"]]
    assert dual.holds and not dual.reason  # HGAL −0.12 against HGL −0.11: slightly below
    assert all(v.reason == "" for v in verdicts.values() if v.holds)
    text = markdown(docs, list(verdicts.values()), {"cpu_model": "x", "cpus": 2}, "cmd", Path("results.md"), Path("."))
    assert "**does not hold**" in text and "already 100 %" in text


def test_experiment_all_writes_every_table_figure_and_the_report(tmp_path: Path) -> None:
    report = tmp_path / "docs" / "results.md"
    argv = ["experiment", "all", "--sims", "2", "--updates", "2", "--task", "single", "--variant", "paper"]
    assert main([*argv, "--workers", "1", "--out", str(tmp_path / "out"), "--report", str(report)]) == 0
    out = tmp_path / "out"
    for name in ("table1", "table2", "table3", "fig10", "fig11"):
        assert json.loads((out / f"{name}.json").read_text())["rows"]
        assert (out / f"{name}.csv").read_text().strip()
    assert {p.name for p in out.glob("*.png")} >= {
        "table1.png",
        "table2.png",
        "table3.png",
        "fig10_paper.png",
        "fig11_paper_single.png",
    }
    text = report.read_text()
    for section in ("Table 1", "Table 2", "Table 3", "Fig. 10", "Fig. 11", "conclusions"):
        assert section in text
    assert "](../out/table2.png)" in text  # image links relative to the report
    verdicts = json.loads((out / "conclusions.json").read_text())["conclusions"]
    assert {v["conclusion"] for v in verdicts} >= {CLAIMS["al_rises"], CLAIMS["hgal_fewer_trials"]}
    assert all(v["holds"] or v["reason"] for v in verdicts)


def test_experiment_all_refuses_one_experiments_options(tmp_path: Path) -> None:
    assert main(["experiment", "all", "--rollouts", "5", "--out", str(tmp_path)]) != 0
    assert main(["experiment", "table2", "--report", str(tmp_path / "results.md"), "--out", str(tmp_path)]) != 0
