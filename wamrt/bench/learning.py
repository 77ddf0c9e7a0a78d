"""``wamrt bench learning``: rollout evaluations per second, the wall time of the paper's Tables 2 and 3, and the
batched AL against the plain loop.

1. Rollout evaluations per second: DMP parameter vectors (float32, around the straight line) → 100-point
   rollouts by the linear map → eq. 5 rewards (path length + segment-exact bottle test), by
   :func:`wamrt.learning.batch.evaluate_rows` on a block of rows, as AL samples and evaluates them, for the
   single- and the dual-arm task, in one process and in ``workers`` processes at once (the sum of their rates).
   Target: >= 3,000,000 /s with 2 workers (single arm). (Until this round the block was columns, whose
   transposition into rows was timed too: about a fifth of the dual arm's time, and sometimes far more,
   docs/learning.md §10.)
2. Tables 2 and 3 in the paper's design (Table 2: K = 5 … 1000 rollouts × 100 updates; Table 3: N = 1, 5, 10, 15,
   20 HGL trials, then AL 20 rollouts × 100 updates), both tasks, ``sims`` simulations (``--count``), on
   ``workers`` processes, per variant: every job of the four tables in one pool map, costliest first
   (:func:`wamrt.learning.experiments.run_plans`). Target: <= 40 s per variant with 2 workers.
3. The batched AL (:func:`wamrt.learning.al.al`, S simulations at once) against S runs of the plain loop
   (:func:`wamrt.learning.al.al_reference`), the same settings, one process, processor time.

Every figure is the median of ``repeats`` runs (the tables: of ``table_repeats``); the JSON carries every run and
the host record (CPU, cores, load before and after).
"""

from __future__ import annotations

import os
import statistics
import time
from concurrent.futures import Executor
from datetime import UTC, datetime
from typing import Any

import numpy as np

from wamrt.learning.al import al, al_reference
from wamrt.learning.batch import evaluate_rows, initial_mean, task_model
from wamrt.learning.experiments import (
    PAPER_ROLLOUTS,
    PAPER_TRIALS,
    paper_tables_plans,
    run_plans,
    warm_up,
    worker_pool,
)
from wamrt.learning.variants import variant
from wamrt.task import task

from .common import host_line, host_record, version_of, write_json

EVAL_TARGET = 3_000_000  # rollout evaluations per second with 2 workers, single-arm task
TABLES_TARGET_S = 40.0  # Tables 2 + 3, both tasks, 100 simulations, 2 workers, one variant
TASKS = ("single", "dual")


def _eval_columns(task_name: str, n: int, seed: int = 0) -> np.ndarray:
    model = task_model(task(task_name))
    rng = np.random.default_rng(seed)
    mean = initial_mean(model)
    return (mean[:, None] + 0.05 * rng.standard_normal((model.dim, n))).astype(np.float32)


def _eval_rate(job: tuple[str, int, float, int]) -> list[float]:
    """Evaluations per second of *repeats* timed runs of about *seconds* each, on batches of *n* columns."""
    task_name, n, seconds, repeats = job
    warm_up()
    model = task_model(task(task_name))
    theta = np.ascontiguousarray(_eval_columns(task_name, n).T)  # rows, as AL's samples are
    evaluate_rows(model, theta[: min(n, 1000)])
    rates = []
    for _ in range(repeats):
        count, t0 = 0, time.perf_counter()
        while count == 0 or time.perf_counter() - t0 < seconds:
            evaluate_rows(model, theta)
            count += n
        rates.append(count / (time.perf_counter() - t0))
    return rates


def _eval_parallel(pool: Executor, workers: int, job: tuple[str, int, float, int]) -> list[float]:
    """Per repeat, the sum of the rates of *workers* processes evaluating at the same time."""
    list(pool.map(_eval_rate, [(job[0], 1000, 0.0, 1)] * workers))  # every worker started and warm
    per_worker = list(pool.map(_eval_rate, [job] * workers))
    return [float(sum(r)) for r in zip(*per_worker, strict=True)]


def _al_ratio(task_name: str, sims: int, rollouts: int, updates: int, seed: int) -> dict[str, float]:
    """Processor seconds of S simulations batched (:func:`al`) and as S plain loops (:func:`al_reference`)."""
    t = task(task_name)
    config = variant("wamrt").al_config(rollouts, updates)
    al(t, config, seed, 1)  # warm
    c0 = time.process_time()
    al(t, config, seed, sims)
    batched = time.process_time() - c0
    c0 = time.process_time()
    for s in range(sims):
        al_reference(t, config, [seed, s])
    plain = time.process_time() - c0
    return {"sims": sims, "rollouts": rollouts, "updates": updates, "batched_s": batched, "plain_s": plain,
            "speedup": plain / max(batched, 1e-12)}  # fmt: skip


def _print_tables(docs: list[dict[str, Any]]) -> None:
    for doc in docs:
        rows = doc["rows"]
        key = "rollouts" if doc["table"] == 2 else "trials"
        head = f"    Table {doc['table']} {doc['task']:<6} {'K' if key == 'rollouts' else 'N'}:"
        print(head + " ".join(f"{r[key]:>5}" for r in rows))
        print(" " * (len(head) - 8) + "success:" + " ".join(f"{r['success']:>5.0f}" for r in rows))
        if doc["table"] == 3:
            print(" " * (len(head) - 8) + "HGL    :" + " ".join(f"{r['hgl_success']:>5.0f}" for r in rows))


def run(
    out: str = "bench/results/learning.json",
    sims: int = 100,
    workers: int = 2,
    seed: int = 0,
    variants: tuple[str, ...] = ("paper", "wamrt"),
    updates: int = 100,
    rollouts: tuple[int, ...] = PAPER_ROLLOUTS,
    trials: tuple[int, ...] = PAPER_TRIALS,
    eval_columns: int = 16384,
    eval_seconds: float = 1.0,
    repeats: int = 5,
    table_repeats: int = 1,
    ratio_sims: int = 4,
    ratio_rollouts: int = 20,
    ratio_updates: int = 20,
) -> dict[str, Any]:
    """Run the learning benchmark, print its figures, write JSON to *out*; returns the document."""
    load_before = os.getloadavg()
    print(
        f"wamrt bench learning: {sims} simulations, {workers} worker(s), variants {', '.join(variants)}"
        f" (load average {load_before[0]:.2f} before)",
        flush=True,
    )
    warm_up()
    rates: dict[str, dict[str, Any]] = {}
    tables: dict[str, Any] = {}
    with worker_pool(workers) as pool:
        for name in TASKS:
            job = (name, eval_columns, eval_seconds, repeats)
            one = _eval_rate(job)
            many = _eval_parallel(pool, workers, job) if pool is not None else one
            rates[name] = {
                "one_process": one,
                "workers": many,
                "one_process_median": statistics.median(one),
                "workers_median": statistics.median(many),
                "scaling": statistics.median(many) / statistics.median(one),
            }
            print(
                f"  rollout evaluations, {name:<6}: {rates[name]['one_process_median'] / 1e6:.2f} M/s in one process,"
                f" {rates[name]['workers_median'] / 1e6:.2f} M/s in {workers} (x{rates[name]['scaling']:.2f};"
                f" medians of {repeats})",
                flush=True,
            )
        for v in variants:
            walls, docs = [], []
            for _ in range(table_repeats):
                plans = paper_tables_plans(variant(v), sims, TASKS, seed, updates, rollouts, trials)
                t0 = time.perf_counter()
                docs = run_plans(plans, pool or 1)
                walls.append(time.perf_counter() - t0)
            cpu = sum(r["cpu_seconds"] for d in docs for r in d["rows"]) + sum(
                d.get("hgl_cpu_seconds", 0.0) for d in docs
            )
            tables[v] = {"wall_s": walls, "wall_median_s": statistics.median(walls), "cpu_s": cpu, "docs": docs}
            print(
                f"  Tables 2 + 3, both tasks, {sims} simulations, variant {v}: {statistics.median(walls):.1f} s wall"
                f" on {workers} worker(s) ({cpu:.1f} processor-s in the jobs; median of {table_repeats})",
                flush=True,
            )
            _print_tables(docs)
    ratios = {name: _al_ratio(name, ratio_sims, ratio_rollouts, ratio_updates, seed) for name in TASKS}
    for name, r in ratios.items():
        print(
            f"  batched AL vs the plain loop, {name:<6}: {r['sims']} simulations x {r['updates']} updates x"
            f" {r['rollouts']} rollouts: {r['batched_s']:.2f} s against {r['plain_s']:.2f} s (x{r['speedup']:.1f})"
        )
    load_after = os.getloadavg()
    single_many = rates["single"]["workers_median"]
    doc: dict[str, Any] = {
        "benchmark": "learning",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": host_record(
            scipy=version_of("scipy"),
            numba=version_of("numba"),
            load_average_before_after=[load_before[0], load_after[0]],
        ),
        "params": {
            "sims": sims,
            "workers": workers,
            "seed": seed,
            "variants": list(variants),
            "updates": updates,
            "rollouts": list(rollouts),
            "trials": list(trials),
            "eval_columns": eval_columns,
            "eval_seconds": eval_seconds,
            "repeats": repeats,
            "table_repeats": table_repeats,
        },
        "rollout_evaluations_per_s": rates,
        "tables": {v: {k: t[k] for k in ("wall_s", "wall_median_s", "cpu_s")} for v, t in tables.items()},
        "table_docs": {v: t["docs"] for v, t in tables.items()},
        "al_vs_plain_loop": ratios,
        "targets": {
            "rollout_evaluations_per_s_at_least": EVAL_TARGET,
            "tables_wall_s_at_most": TABLES_TARGET_S,
            "rollout_evaluations_met": single_many >= EVAL_TARGET,
            "tables_met": {v: t["wall_median_s"] <= TABLES_TARGET_S for v, t in tables.items()},
        },
    }
    t = doc["targets"]
    print(
        f"  targets: >= {EVAL_TARGET / 1e6:.0f} M evaluations/s with {workers} workers"
        f" {'met' if t['rollout_evaluations_met'] else 'MISSED'} ({single_many / 1e6:.2f} M/s);"
        + "".join(
            f" Tables 2 + 3 ({v}) <= {TABLES_TARGET_S:.0f} s {'met' if ok else 'MISSED'};"
            for v, ok in t["tables_met"].items()
        )
        + f" load average {load_after[0]:.2f} after"
    )
    print(f"wrote {write_json(doc, out)}")
    return doc


def main(count: int | None = None, out: str = "bench/results/learning.json", **kwargs: Any) -> int:
    """Entry point in the shape of the other benchmarks: ``count`` is the simulations per table row (default 100),
    ``seconds`` the duration of each timed evaluation run."""
    if "seconds" in kwargs:
        kwargs["eval_seconds"] = kwargs.pop("seconds")
    print(host_line(), flush=True)
    doc = run(out=out, sims=count or 100, **kwargs)
    met = doc["targets"]
    return 0 if met["rollout_evaluations_met"] and all(met["tables_met"].values()) else 1
