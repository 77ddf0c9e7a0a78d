"""``wamrt experiment all``'s report: each of the paper's conclusions tested on our numbers, and ``results.md``.

:func:`conclusions` takes the documents of Tables 1-3 and Fig. 10 (as :mod:`wamrt.cli.experiment` returns them)
and gives, per conclusion, variant and task, ``holds`` True/False with the figures that decide it and, when it
does not hold, the reason in those figures. :func:`markdown` renders everything beside the paper's numbers.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

SUCCESS = 90.0  # % success at which "needs N rollouts / trials" is counted
SLIGHT = 0.1  # a reward difference up to this is "slightly" (the dual task's rewards are halved, eq. 5)


@dataclass(frozen=True)
class Verdict:
    """One of the paper's conclusions on one variant and task."""

    conclusion: str  # the paper's claim, in words
    variant: str
    task: str
    holds: bool
    figures: str  # the numbers that decide it
    reason: str  # why it does not hold ("" when it does)


CLAIMS = {
    "al_rises": "AL's success rises with the rollouts per update (Table 2)",
    "hgl_beats_al": "HGL beats the AL average, except after the novice's first 5 trials (Tables 1, 2)",
    "al_most_rollouts": "AL needs the most rollouts and ends lowest (Tables 1-3, Fig. 10)",
    "hgal_fewer_trials": "HGAL needs fewer user trials than HGL for the same success (Table 3)",
    "dual_hgal_below_hgl": "dual-arm HGAL ends slightly below HGL (Table 3, dual arm)",
}


def _rows(doc: dict[str, Any] | None, variant: str, task: str) -> list[dict[str, Any]]:
    if not doc:
        return []
    for t in doc.get("tables", []):
        if t.get("variant") == variant and t.get("task") == task:
            return list(t["rows"])
    return []


def _first(rows: Iterable[dict[str, Any]], key: str, value: str, at_least: float) -> int | None:
    """The smallest ``key`` among rows whose ``value`` reaches *at_least*."""
    hits = [int(r[key]) for r in rows if r[value] >= at_least]
    return min(hits) if hits else None


def _verdict(claim: str, variant: str, task: str, holds: bool, figures: str, reason: str) -> Verdict:
    return Verdict(CLAIMS[claim], variant, task, holds, figures, "" if holds else reason)


def conclusions(docs: dict[str, dict[str, Any]]) -> list[Verdict]:
    """Every claim of :data:`CLAIMS` on every variant and task the documents hold."""
    out: list[Verdict] = []
    t1, t2, t3, f10 = (docs.get(k) for k in ("table1", "table2", "table3", "fig10"))
    pairs = sorted({(t["variant"], t["task"]) for d in (t1, t2, t3) if d for t in d.get("tables", [])})
    for variant, task in pairs:
        r1, r2, r3 = _rows(t1, variant, task), _rows(t2, variant, task), _rows(t3, variant, task)
        if r2:
            ks = [r["rollouts"] for r in r2]
            s = [r["success"] for r in r2]
            drops = [f"{a}→{b}" for a, b in itertools.pairwise(s) if b < a - 10]
            rises = s[-1] - s[0] >= 30 and not drops
            out.append(
                _verdict(
                    "al_rises",
                    variant,
                    task,
                    rises,
                    f"K = {ks[0]}: {s[0]:.0f} %, K = {ks[-1]}: {s[-1]:.0f} %",
                    f"success is already {s[0]:.0f} % at K = {ks[0]} (the paper: far lower)"
                    if s[-1] - s[0] < 30
                    else f"success falls by more than 10 points ({', '.join(drops)})",
                )
            )
        if r1 and r2:
            al_avg = sum(r["reward"] for r in r2) / len(r2)
            by_n = {r["trials"]: r["hgl_reward"] for r in r1}
            later = {n: v for n, v in by_n.items() if n > 5}
            novice_below = 5 in by_n and by_n[5] < al_avg
            later_above = bool(later) and all(v > al_avg for v in later.values())
            fig = f"AL average {al_avg:.3f}; HGL " + ", ".join(f"N={n}: {v:.3f}" for n, v in sorted(by_n.items()))
            reasons = []
            if not later_above:
                worse = [n for n, v in later.items() if v <= al_avg]
                reasons.append(f"HGL after N = {worse} trials is not above AL's average")
            if not novice_below:
                reasons.append("HGL after the novice's first 5 trials already beats AL's average")
            out.append(_verdict("hgl_beats_al", variant, task, novice_below and later_above, fig, "; ".join(reasons)))
        if r1 and r2 and r3:
            updates = float((t2 or {}).get("tables", [{}])[0].get("updates", 100))
            al_k = _first(r2, "rollouts", "success", SUCCESS)
            hgal_n = _first(r3, "trials", "success", SUCCESS)
            hgl_n = _first(r1, "trials", "success_pct", SUCCESS)
            hgal_k = float(r3[0].get("rollouts", 20))
            al_cost = None if al_k is None else al_k * updates
            hgal_cost = None if hgal_n is None else hgal_n + hgal_k * updates
            al_end = next((r["reward"] for r in r2 if r["rollouts"] == 20), r2[0]["reward"])
            hgal_end = max(r["reward"] for r in r3)
            hgl_end = max(r["hgl_reward"] for r in r1)
            most = al_cost is None or all(c is None or al_cost > c for c in (hgal_cost,))
            lowest = al_end < hgal_end and al_end < hgl_end
            fig = (
                f"rollouts to {SUCCESS:.0f} %: AL {al_cost if al_cost is not None else '> all'}, HGAL "
                f"{hgal_cost if hgal_cost is not None else '> all'} (N = {hgal_n} trials + AL), HGL {hgl_n} trials; "
                f"final reward AL(K=20) {al_end:.3f}, HGAL {hgal_end:.3f}, HGL {hgl_end:.3f}"
            )
            reasons = []
            if not most:
                reasons.append(
                    f"AL reaches {SUCCESS:.0f} % after {al_cost:.0f} rollouts (the paper's AL needed K = 50 × 100 = "
                    f"5000 on the single task, 1000 × 100 on the dual), fewer than HGAL's {hgal_cost}: this AL "
                    "explores the task far better than the paper's did"
                )
            if not lowest:
                reasons.append(
                    "AL's final reward is not the lowest: its trajectories hug the bottles (a short path), while the "
                    "synthetic user's S-shaped corrections, which HGL and HGAL keep, are longer"
                )
            out.append(_verdict("al_most_rollouts", variant, task, most and lowest, fig, "; ".join(reasons)))
        if r3:
            hgl_best = max(r["hgl_success"] for r in r3)
            target = min(SUCCESS, hgl_best)
            n_hgal = _first(r3, "trials", "success", target)
            n_hgl = _first(r3, "trials", "hgl_success", target)
            holds = n_hgal is not None and (n_hgl is None or n_hgal < n_hgl)
            fig = f"first N reaching {target:.0f} %: HGAL {n_hgal}, HGL {n_hgl}; " + ", ".join(
                f"N={r['trials']}: HGAL {r['success']:.0f} % / HGL {r['hgl_success']:.0f} %" for r in r3
            )
            reason = (
                "HGAL and HGL reach it at the same N (HGL alone already succeeds there)"
                if n_hgal is not None and n_hgl is not None and n_hgal == n_hgl
                else "HGAL needs more trials than HGL"
            )
            out.append(_verdict("hgal_fewer_trials", variant, task, holds, fig, reason))
        if r3 and task == "dual":
            hgal_r = sum(r["reward"] for r in r3) / len(r3)
            hgl_r = sum(r["hgl_reward"] for r in r3) / len(r3)
            below = hgal_r < hgl_r and hgl_r - hgal_r <= SLIGHT
            fig = f"mean over N: HGAL {hgal_r:.3f}, HGL {hgl_r:.3f}"
            reason = (
                f"HGAL ends above HGL (by {hgal_r - hgl_r:.3f}): AL's 100 updates repair the merged path's knocks"
                if hgal_r >= hgl_r
                else f"HGAL is {hgl_r - hgal_r:.3f} below HGL, more than slightly"
            )
            out.append(_verdict("dual_hgal_below_hgl", variant, task, below, fig, reason))
    del f10  # Fig. 10 shows the same curves the tables summarise
    return out


def _md_table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join("–" if c is None else str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _pct(x: float | None) -> str | None:
    return None if x is None else f"{x:.0f}"


def _image(report: Path, out: Path, name: str) -> str:
    rel = os.path.relpath(out / name, report.parent)
    return f"![{name}]({rel})"


def markdown(
    docs: dict[str, dict[str, Any]],
    verdicts: list[Verdict],
    host: dict[str, Any],
    command: str,
    report: Path,
    out: Path,
) -> str:
    """``results.md``: how it was made, every table beside the paper, the figures, and the verdicts."""
    parts = [
        "# Results: the paper's experiments, ours beside the published numbers",
        "",
        f"Generated by `{command}` ({sum(d.get('seconds', 0.0) for d in docs.values()):.0f} s in all; host: "
        f"{host.get('cpu_model', '?')}, {host.get('cpus', '?')} CPUs, load average "
        f"{' '.join(f'{x:.2f}' for x in host.get('load_average_1_5_15') or [])} at the start). "
        "Do not edit by hand: run the command again. Variants: `paper` is the paper's algorithm as written, "
        "`wamrt` the project's improvements (docs/learning.md §9). The synthetic user is a novice growing familiar "
        "with the task (docs/learning.md §7.1).",
    ]
    t1 = docs.get("table1")
    if t1:
        parts += ["", "## Table 1: HGL reward after N trials", ""]
        rows = []
        for t in t1["tables"]:
            for r in t["rows"]:
                rows.append(
                    [
                        t["variant"],
                        t["task"],
                        r["trials"],
                        f"{r['hgl_reward']:.3f}",
                        f"{r['hgl_reward_median']:.3f}",
                        _pct(r["success_pct"]),
                        r["paper"],
                    ]
                )
        parts.append(_md_table(["variant", "task", "N", "HGL reward (mean)", "median", "success %", "the paper"], rows))
        parts += [
            "",
            f"The paper: {t1['paper']['novice_after_5']} after its user's first 5 trials (a bottle "
            f"knocked), about {t1['paper']['good_path']} for a good single-arm path.",
            "",
            _image(report, out, "table1.png"),
        ]
    t2 = docs.get("table2")
    if t2:
        updates = t2["tables"][0]["updates"]
        parts += ["", f"## Table 2: AL success % after {updates} updates, per rollouts per update", ""]
        for task in sorted({t["task"] for t in t2["tables"]}, key=["single", "dual"].index):
            mine = [t for t in t2["tables"] if t["task"] == task]
            ks = [r["rollouts"] for r in mine[0]["rows"]]
            paper = mine[0].get("paper") or {}
            rows = [[f"ours, {t['variant']}", *(_pct(r["success"]) for r in t["rows"])] for t in mine]
            rows.append(["the paper", *(paper.get(k, paper.get(str(k))) for k in ks)])
            parts += [f"**{task} arm**", "", _md_table(["K", *map(str, ks)], rows), ""]
        parts.append(_image(report, out, "table2.png"))
    t3 = docs.get("table3")
    if t3:
        first = t3["tables"][0]
        parts += [
            "",
            f"## Table 3: HGAL success % per N HGL rollouts "
            f"(AL {first['updates']} updates × {first['rollouts']} rollouts)",
            "",
        ]
        for task in sorted({t["task"] for t in t3["tables"]}, key=["single", "dual"].index):
            mine = [t for t in t3["tables"] if t["task"] == task]
            ns = [r["trials"] for r in mine[0]["rows"]]
            paper = mine[0].get("paper") or {}
            rows = []
            for t in mine:
                rows.append([f"HGAL, {t['variant']}", *(_pct(r["success"]) for r in t["rows"])])
                rows.append([f"HGL alone, {t['variant']}", *(_pct(r["hgl_success"]) for r in t["rows"])])
            rows.append(["the paper (HGAL)", *(paper.get(n, paper.get(str(n))) for n in ns)])
            parts += [f"**{task} arm**", "", _md_table(["N", *map(str, ns)], rows), ""]
        parts.append(_image(report, out, "table3.png"))
    f10 = docs.get("fig10")
    if f10:
        parts += [
            "",
            "## Fig. 10: learning curves",
            "",
            f"AL with {', '.join(map(str, f10['al_rollouts']))} rollouts per update ({f10['sims']} simulations); "
            f"HGAL from 1 (black) and 5 HGL rollouts of {f10['users']} novice users, AL 20 rollouts per update; "
            "HGL after 5, 10, 15, 20 trials as dashed levels.",
            "",
        ]
        parts += [_image(report, out, f"fig10_{v}.png") for v in f10["curves"]]
    f11 = docs.get("fig11")
    if f11:
        st = f11["settings"]
        parts += [
            "",
            "## Fig. 11: the best trajectories",
            "",
            f"The paper's settings: HGL from {st['hgl_samples']} samples of one novice user, AL with "
            f"{st['al_rollouts']} rollouts per update, HGAL from the same samples with AL at "
            f"{st['hgal_rollouts']}; the best of {st['sims']} simulations.",
            "",
        ]
        rows = [
            [task, v, *(f"{rw[m]:.3f}" for m in ("HGL", "AL", "HGAL"))]
            for task, per in f11["tasks"].items()
            for v, d in per.items()
            for rw in [d["rewards"]]
        ]
        parts += [_md_table(["task", "variant", "HGL", "AL", "HGAL"], rows), ""]
        parts += [_image(report, out, f"fig11_{v}_{task}.png") for task, per in f11["tasks"].items() for v in per]
    if verdicts:
        parts += ["", "## The paper's conclusions on our numbers", ""]
        rows = [
            [v.conclusion, v.variant, v.task, "holds" if v.holds else "**does not hold**", v.figures, v.reason or ""]
            for v in verdicts
        ]
        parts.append(_md_table(["conclusion", "variant", "task", "verdict", "figures", "why not"], rows))
    return "\n".join(parts) + "\n"


def verdict_docs(verdicts: list[Verdict]) -> list[dict[str, Any]]:
    return [asdict(v) for v in verdicts]
