"""``wamrt experiment table1|table2|table3|fig10|fig11``: the paper's results, ours beside the published ones.

Every experiment prints a table, writes ``<out>/<name>.json`` and ``.csv`` (atomically) and, for the figures,
PNGs. Seeds derive from ``--seed``; the same command gives the same numbers. ``--variant paper|wamrt|both``
(default both) runs each experiment in the paper's algorithm, wamrt's, or both
(:mod:`wamrt.learning.variants`); every table row and JSON record names its variant.
"""

from __future__ import annotations

import argparse
import csv
import io
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wamrt.errors import WamrtError
from wamrt.files import atomic_write_bytes, atomic_write_json
from wamrt.progress import Progress
from wamrt.task import task as task_by_name

from . import experiment_plots as plots
from .common import int_list, non_negative_int, positive_int

if TYPE_CHECKING:
    from wamrt.learning.variants import Variant
    from wamrt.sample import Sample
    from wamrt.task import Task

TABLE1_TRIALS = (5, 10, 15, 20)


def _tasks(which: str) -> list[str]:
    return ["single", "dual"] if which == "both" else [which]


def _variants(args: argparse.Namespace) -> list[Variant]:
    from wamrt.learning.variants import variants

    return variants(args.variant)


def _variants_doc(chosen: list[Variant]) -> dict[str, Any]:
    return {v.name: v.describe() for v in chosen}


def _write(out: Path, name: str, doc: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    atomic_write_json(out / f"{name}.json", doc)
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    atomic_write_bytes(out / f"{name}.csv", buf.getvalue().encode())
    print(f"wrote {out / name}.json and .csv")


def table1(args: argparse.Namespace) -> dict[str, Any]:
    """HGL after 5/10/15/20 trials of novice synthetic users who grow familiar with the task (the paper's Table 1:
    its one user's HGL trajectory after 5 trials knocked a bottle, −1.127; a good path scores about −0.099)."""
    from wamrt.learning.experiments import PAPER_GOOD_PATH, PAPER_TABLE1_NOVICE, hgl_reward_table, worker_pool

    tasks, chosen = _tasks(args.task), _variants(args)
    bar = Progress(len(chosen) * len(tasks), "table 1")
    tables = []
    with worker_pool(args.workers) as pool:
        for v in chosen:
            for name in tasks:
                tables.append(hgl_reward_table(name, TABLE1_TRIALS, args.sims, args.seed, v, pool or 1))
                bar.step(note=f"{v.name} {name}")
    rows = [{"variant": t["variant"], "task": t["task"], **r} for t in tables for r in t["rows"]]
    print(
        f"\nTable 1 (HGL reward after N trials of a novice synthetic user, {args.sims} users; the paper's one user: "
        f"{PAPER_TABLE1_NOVICE} after 5 trials, about {PAPER_GOOD_PATH} for a good single-arm path)"
    )
    print(f"{'variant':<8} {'task':<7} {'trials':>6} {'HGL reward':>11} {'median':>8} {'success':>8} {'paper':>8}")
    for row in rows:
        paper = "-" if row["paper"] is None else f"{row['paper']:.3f}"
        print(
            f"{row['variant']:<8} {row['task']:<7} {row['trials']:>6} {row['hgl_reward']:>11.4f} "
            f"{row['hgl_reward_median']:>8.4f} {row['success_pct']:>7.0f}% {paper:>8}"
        )
    _print_variant_times(tables)
    plots.table1(tables, args.out / "table1.png")
    return {
        "table": 1,
        "sims": args.sims,
        "seed": args.seed,
        "variants": _variants_doc(chosen),
        "paper": {"novice_after_5": PAPER_TABLE1_NOVICE, "good_path": PAPER_GOOD_PATH},
        "tables": tables,
        "rows": rows,
    }


def _success_table(args: argparse.Namespace, which: int) -> dict[str, Any]:
    if which == 3:
        return _table3(args)
    from wamrt.learning.experiments import PAPER_ROLLOUTS, al_success_table, worker_pool

    chosen = _variants(args)
    rollouts = list(args.rollouts or PAPER_ROLLOUTS)
    tables = []
    bar = Progress(len(chosen) * len(_tasks(args.task)), f"table {which}")
    with worker_pool(args.workers) as pool:
        for v in chosen:
            for name in _tasks(args.task):
                tables.append(
                    al_success_table(name, rollouts, args.sims, args.updates, args.seed, variant=v, workers=pool or 1)
                )
                bar.step(note=f"{v.name} {name}")
    rows = []
    print(f"\nTable 2 (AL success % over {args.sims} simulations after {args.updates} updates, per variant)")
    for name in _tasks(args.task):
        mine = [t for t in tables if t["task"] == name]
        paper = mine[0].get("paper") or {}
        print(f"  {name:<6} {'N (rollouts/update)':<22}" + " ".join(f"{k:>5}" for k in rollouts))
        for t in mine:
            label = f"ours, {t['variant']} variant"
            print(
                f"         {label:<22}"
                + " ".join(f"{r['success']:>5.0f}" for r in t["rows"])
                + f"  ({t['seconds']:.1f} s)"
            )
        print(f"         {'the paper':<22}" + " ".join(f"{paper.get(k, '-'):>5}" for k in rollouts))
        for t in mine:
            for r in t["rows"]:
                rows.append(
                    {
                        "variant": t["variant"],
                        "task": t["task"],
                        "rollouts": r["rollouts"],
                        "success_pct": r["success"],
                        "reward": r["reward"],
                        "paper_pct": paper.get(r["rollouts"]),
                    }
                )
    _print_variant_times(tables)
    plots.table2(tables, args.out / "table2.png")
    return {"table": 2, "variants": _variants_doc(chosen), "tables": tables, "rows": rows}


def _table3(args: argparse.Namespace) -> dict[str, Any]:
    """Table 3 as the paper designed it: HGAL success per N = HGL rollouts (a novice's trials), AL fixed."""
    from wamrt.learning.experiments import PAPER_TRIALS, TABLE3_ROLLOUTS, hgal_success_table, worker_pool

    chosen = _variants(args)
    trials = list(args.trials or PAPER_TRIALS)
    ks = list(args.rollouts or (TABLE3_ROLLOUTS,))
    tables = []
    bar = Progress(len(chosen) * len(_tasks(args.task)) * len(ks), "table 3")
    with worker_pool(args.workers) as pool:
        for v in chosen:
            for name in _tasks(args.task):
                for k in ks:
                    doc = hgal_success_table(name, trials, args.sims, args.updates, k, args.seed, v, pool or 1)
                    tables.append(doc)
                    bar.step(note=f"{v.name} {name} K={k}")
    print(
        f"\nTable 3 (HGAL success % over {args.sims} simulations: N = HGL rollouts, a novice synthetic user's first "
        f"N trials, then AL {args.updates} updates x K rollouts; the paper: K = 20, 100 updates)"
    )
    rows = []
    for name in _tasks(args.task):
        for k in ks:
            mine = [t for t in tables if t["task"] == name and t["rollouts"] == k]
            paper = mine[0].get("paper") or {}
            print(f"  {name:<6} K={k:<4} {'N (HGL rollouts)':<24}" + " ".join(f"{n:>6}" for n in trials))
            for t in mine:
                hgl_row = " ".join(f"{r['hgl_success']:>6.1f}" for r in t["rows"])
                hgal_row = " ".join(f"{r['success']:>6.1f}" for r in t["rows"])
                print(f"                {'HGL alone, ' + t['variant']:<24}" + hgl_row)
                print(
                    f"                {'HGAL, ' + t['variant'] + ' variant':<24}"
                    + hgal_row
                    + f"  ({t['seconds']:.1f} s)"
                )
            print(f"                {'the paper (HGAL)':<24}" + " ".join(f"{paper.get(n, '-'):>6}" for n in trials))
            for t in mine:
                for r in t["rows"]:
                    rows.append(
                        {
                            "variant": t["variant"],
                            "task": t["task"],
                            "trials": r["trials"],
                            "rollouts": k,
                            "updates": args.updates,
                            "success_pct": r["success"],
                            "reward": r["reward"],
                            "hgl_success_pct": r["hgl_success"],
                            "hgl_reward": r["hgl_reward"],
                            "paper_pct": r["paper"],
                        }
                    )
    _print_variant_times(tables)
    plots.table3(tables, args.out / "table3.png")
    return {"table": 3, "variants": _variants_doc(chosen), "tables": tables, "rows": rows}


def _print_variant_times(tables: list[dict[str, Any]]) -> None:
    spent: dict[str, float] = {}
    for t in tables:
        spent[t["variant"]] = spent.get(t["variant"], 0.0) + t["seconds"]
    print("  wall time per variant: " + ", ".join(f"{v} {sec:.1f} s" for v, sec in spent.items()))


def _novice_users(task: Task, sims: int, seed: int, trials: int, tag: int) -> list[list[Sample]]:
    """*sims* novice synthetic users' first *trials* corrections (Table 1's familiarity curve), seeded."""
    from wamrt.learning.experiments import familiarity_curve, user_samples

    seeds = np.random.SeedSequence([seed, tag, len(task.arms)]).spawn(sims)
    return [user_samples(task, trials, np.random.default_rng(s), familiarity_curve(trials)) for s in seeds]


FIG10_AL_ROLLOUTS = (20, 100, 1000)
FIG10_HGAL_TRIALS = (1, 5)
FIG10_USERS = 20  # novice users for the HGL levels and HGAL curves, and simulations for the AL curves


def fig10(args: argparse.Namespace) -> dict[str, Any]:
    """Fig. 10, learning curves (the mean over simulations of the reward of the mean trajectory per update): AL
    per rollouts per update, HGAL (AL 20 rollouts per update) from N HGL rollouts of a novice user, the one-rollout
    curve in black, and HGL after 5/10/15/20 trials as dashed levels; per variant and task."""
    from wamrt.learning.al import al, hgal_init

    chosen = _variants(args)
    ks = list(args.rollouts or FIG10_AL_ROLLOUTS)
    users = min(args.sims, FIG10_USERS)
    curves: dict[str, Any] = {}
    bar = Progress(len(chosen) * len(_tasks(args.task)), "fig. 10")
    for v in chosen:
        panels: dict[str, dict[str, Any]] = {}
        for name in _tasks(args.task):
            task = task_by_name(name)
            people = _novice_users(task, users, args.seed, max(TABLE1_TRIALS), 10)
            al_curves = {
                k: al(task, v.al_config(k, args.updates), [args.seed, 11, k], users).curve.mean(axis=0).tolist()
                for k in ks
            }
            hgl_levels, hgal_curves = {}, {}
            for n in sorted({*TABLE1_TRIALS, *FIG10_HGAL_TRIALS}):
                firsts = [v.hgl(p[:n], task) for p in people]
                if n in TABLE1_TRIALS:
                    hgl_levels[n] = float(np.mean([f.reward for f in firsts]))
                if n in FIG10_HGAL_TRIALS:
                    cfg = v.al_config(20, args.updates)
                    starts = [hgal_init(task, p[:n], f, cfg) for p, f in zip(people, firsts, strict=True)]
                    mean, cov = np.stack([m for m, _ in starts]), np.stack([c for _, c in starts])
                    res = al(task, cfg, [args.seed, 12, n], users, mean, cov)
                    hgal_curves[n] = res.curve.mean(axis=0).tolist()
            panels[name] = {"al": al_curves, "hgal": hgal_curves, "hgl": hgl_levels}
            bar.step(note=f"{v.name} {name}")
        plots.fig10(panels, args.out / f"fig10_{v.name}.png", f"Fig. 10 ({v.name} variant): learning curves")
        curves[v.name] = panels
    rows = [
        {"variant": vn, "task": task, "curve": f"{kind} {key}", "update": i, "reward": val}
        for vn, panels in curves.items()
        for task, p in panels.items()
        for kind in ("al", "hgal")
        for key, c in p[kind].items()
        for i, val in enumerate(c)
    ] + [
        {"variant": vn, "task": task, "curve": f"hgl {n}", "update": None, "reward": level}
        for vn, panels in curves.items()
        for task, p in panels.items()
        for n, level in p["hgl"].items()
    ]
    return {
        "figure": 10,
        "variants": _variants_doc(chosen),
        "users": users,
        "sims": users,  # the AL curves' simulations: a mean curve needs no more (Tables 2 and 3 run --sims)
        "al_rollouts": ks,
        "hgal": {"trials": list(FIG10_HGAL_TRIALS), "rollouts": 20, "updates": args.updates},
        "curves": curves,
        "rows": rows,
    }


FIG11_HGL_SAMPLES, FIG11_AL_ROLLOUTS, FIG11_SIMS = 20, 1000, 10


def fig11(args: argparse.Namespace) -> dict[str, Any]:
    """Fig. 11 with the paper's settings: the best trajectories of HGL from 20 user samples, AL with 1000 rollouts
    per update and HGAL (from the same 20 samples, AL 20 rollouts per update), over the scene; per variant."""
    from wamrt.learning.al import al

    chosen = _variants(args)
    sims = min(args.sims, FIG11_SIMS)
    doc: dict[str, Any] = {
        "figure": 11,
        "variants": _variants_doc(chosen),
        "settings": {
            "hgl_samples": FIG11_HGL_SAMPLES,
            "al_rollouts": FIG11_AL_ROLLOUTS,
            "hgal_rollouts": 20,
            "updates": args.updates,
            "sims": sims,
        },
        "tasks": {},
    }
    rows = []
    for v in chosen:
        for name in _tasks(args.task):
            task = task_by_name(name)
            samples = _novice_users(task, 1, args.seed, FIG11_HGL_SAMPLES, 20)[0]
            first = v.hgl(samples, task)
            learned = {"HGL": first.trajectories}
            rewards = {"HGL": first.reward}
            res = al(task, v.al_config(FIG11_AL_ROLLOUTS, args.updates), [args.seed, 21], sims)
            best = int(np.argmax(res.reward))
            learned["AL"] = {k: p[best] for k, p in res.trajectories(task).items()}
            rewards["AL"] = float(res.reward[best])
            _, res = v.hgal(task, samples, 20, args.updates, np.random.default_rng([args.seed, 22]), sims, first)
            best = int(np.argmax(res.reward))
            learned["HGAL"] = {k: p[best] for k, p in res.trajectories(task).items()}
            rewards["HGAL"] = float(res.reward[best])
            title = f"Fig. 11 ({v.name} variant, {name} arm): " + ", ".join(f"{m} {r:.3f}" for m, r in rewards.items())
            plots.scene(task, samples, learned, args.out / f"fig11_{v.name}_{name}.png", title)
            doc["tasks"].setdefault(name, {})[v.name] = {
                "rewards": rewards,
                "trajectories": {m: {a: np.asarray(p).tolist() for a, p in t.items()} for m, t in learned.items()},
            }
            for m, t in learned.items():
                for a, p in t.items():
                    rows += [
                        {
                            "variant": v.name,
                            "task": name,
                            "method": m,
                            "arm": a,
                            "index": i,
                            "x": float(x),
                            "y": float(y),
                        }
                        for i, (x, y) in enumerate(np.asarray(p)[:, :2])
                    ]
    return {**doc, "rows": rows}


RUNNERS = {
    "table1": table1,
    "table2": lambda a: _success_table(a, 2),
    "table3": lambda a: _success_table(a, 3),
    "fig10": fig10,
    "fig11": fig11,
}


def _run_one(args: argparse.Namespace, name: str) -> dict[str, Any]:
    """Run experiment *name*, write its JSON and CSV; the document (rows included)."""
    t0 = time.perf_counter()
    doc = RUNNERS[name](args)
    doc["seconds"] = time.perf_counter() - t0
    rows = doc.pop("rows")
    _write(args.out, name, {**doc, "rows": rows}, rows)
    print(f"{name} took {doc['seconds']:.1f} s")
    return {**doc, "rows": rows}


def run_all(args: argparse.Namespace) -> int:
    """Every table and figure, then the paper's conclusions tested and ``results.md`` (``--report``)."""
    from wamrt.bench.common import host_line, host_record

    from . import experiment_report as report

    host = host_record()
    print(host_line(host))
    if args.rollouts or args.trials:
        raise WamrtError("experiment all runs the paper's settings: --rollouts and --trials are for one experiment")
    docs = {name: _run_one(args, name) for name in RUNNERS}
    verdicts = report.conclusions(docs)
    print("\nThe paper's conclusions on our numbers:")
    for v in verdicts:
        print(f"  [{'holds' if v.holds else 'DOES NOT HOLD'}] {v.variant} {v.task}: {v.conclusion}: {v.figures}")
        if v.reason:
            print(f"      why not: {v.reason}")
    command = "wamrt experiment all " + " ".join(
        f"--{k} {getattr(args, k)}" for k in ("sims", "seed", "updates", "workers") if getattr(args, k) is not None
    )
    path = Path(args.report) if args.report else args.out / "results.md"
    seconds = {k: float(d["seconds"]) for k, d in docs.items()}
    summary = {"host": host, "command": command, "conclusions": report.verdict_docs(verdicts), "seconds": seconds}
    atomic_write_json(args.out / "conclusions.json", summary)
    atomic_write_bytes(path, report.markdown(docs, verdicts, host, command, path, args.out).encode())
    print(f"wrote {path}; experiment all took {sum(seconds.values()):.1f} s")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    args.out = Path(args.out)
    if args.paper_like:
        warnings.warn("--paper-like is deprecated: use --variant paper (its alias)", FutureWarning, stacklevel=1)
        if args.variant not in (None, "paper"):
            raise WamrtError(f"--paper-like is --variant paper; it contradicts --variant {args.variant}")
        args.variant = "paper"
    args.variant = args.variant or "both"
    if args.name == "all":
        return run_all(args)
    if args.report:
        raise WamrtError("--report is for experiment all")
    _run_one(args, args.name)
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    ex = sub.add_parser("experiment", help="reproduce the paper's tables and figures")
    ex.add_argument("name", choices=[*RUNNERS, "all"], help="one table or figure, or all of them and results.md")
    ex.add_argument("--sims", type=positive_int, default=100, help="simulations (users for table1) per row")
    ex.add_argument("--seed", type=non_negative_int, default=0)
    ex.add_argument("--task", choices=["single", "dual", "both"], default="both")
    ex.add_argument("--updates", type=positive_int, default=100, help="REPS updates (AL, HGAL)")
    ex.add_argument(
        "--rollouts",
        type=int_list(positive_int),
        help="comma-separated rollouts per update (default: the paper's 5..1000)",
    )
    ex.add_argument(
        "--variant",
        choices=["paper", "wamrt", "both"],
        help="the paper's algorithm, wamrt's improvements, or both (default)",
    )
    ex.add_argument(
        "--trials",
        type=int_list(positive_int),
        help="table3: comma-separated N = HGL rollouts (default the paper's 1,5,10,15,20); with table3 --rollouts "
        "is AL's rollouts per update (default the paper's 20)",
    )
    ex.add_argument("--paper-like", action="store_true", help="deprecated alias of --variant paper")
    ex.add_argument("--workers", type=positive_int, default=2, help="worker processes")
    ex.add_argument("--out", default="wamrt-experiments", help="directory for JSON, CSV and figures")
    ex.add_argument("--report", help="all: where to write the Markdown report (default: results.md in --out)")
    ex.set_defaults(func=cmd_experiment)
