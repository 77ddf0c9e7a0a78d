"""The paper's learning experiments as functions: a synthetic user's corrections, Table 2 (AL), Table 3 (HGAL).

Success = the share of independent simulations whose final trajectory (the rollout of the final mean) knocks no
bottle (eq. 5's B = 0). Every simulation of a table row runs batched in one call of :func:`wamrt.learning.al.al`;
rows can be spread over worker processes. Seeds derive from one integer, so a table is reproducible and does not
depend on the number of workers.

Table 3 is the paper's design (:func:`hgal_success_table`): N = the number of HGL rollouts (a novice user's first
N trials), AL fixed at 100 updates × 20 rollouts per update. The earlier sweep over AL's rollouts per update from
a practised user's 5 trials is :func:`hgal_rollouts_table`. Both run in a :class:`~wamrt.learning.variants.Variant`
(or an :class:`~wamrt.learning.al.ALConfig`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d

from wamrt.sample import Sample
from wamrt.task import Task
from wamrt.task import task as task_by_name

from . import heap
from .al import ALConfig, al, hgal_init
from .hgl import AlignMemo, HGLOptions, geometric_rewards, hgl
from .variants import WAMRT, Variant

# Rollouts per update of the paper's Table 2, and its success percentages (docs/learning.md §7).
PAPER_ROLLOUTS = (5, 10, 15, 20, 50, 100, 200, 500, 1000)
PAPER_TABLE2 = {
    "single": (24, 34, 42, 75, 90, 98, 100, 100, 100),
    "dual": (4, 12, 12, 24, 30, 42, 64, 76, 100),
}
# Table 3: N = HGL rollouts (user trials) before AL at 100 updates × 20 rollouts; HGAL success % (§7).
PAPER_TRIALS = (1, 5, 10, 15, 20)
PAPER_TABLE3 = {
    "single": (98.8, 100.0, 100.0, 100.0, 100.0),
    "dual": (49.9, 84.0, 90.0, 92.0, 96.0),
}
TABLE3_ROLLOUTS, TABLE3_UPDATES = 20, 100  # the paper's AL part of HGAL in Table 3


def synthetic_correction(
    original: np.ndarray,
    rng: np.random.Generator,
    side: float = 1.0,
    amplitude: tuple[float, float] = (0.05, 0.16),
    cut: tuple[int, int] = (28, 38),
    connect: tuple[int, int] = (84, 92),
    step: tuple[float, float] = (0.006, 0.010),
    noise: float = 0.002,
) -> tuple[int, np.ndarray, int, float]:
    """One synthetic intervention on the single-arm line: (I_cut, guided points, I_con, detour amplitude).

    The user stops the robot at I_cut before the first bottle, moves the tool sideways by the amplitude (to
    ``side``), along the line past both bottles, and back to the line at I_con; the hand moves at a random
    speed and jitters (smoothed noise of ``noise`` m).
    """
    i_cut = int(rng.integers(cut[0], cut[1] + 1))
    i_con = int(rng.integers(connect[0], connect[1] + 1))
    amp = float(rng.uniform(*amplitude))
    p0, p3 = original[i_cut], original[i_con]
    along = p3 - p0
    lateral = side * np.array([1.0, 0.0])
    p1 = p0 + 0.12 * along + amp * lateral
    p2 = p0 + 0.88 * along + amp * lateral
    corners = np.stack([p0, p1, p2, p3])
    dense = np.concatenate([np.linspace(a, b, 200, endpoint=False) for a, b in itertools.pairwise(corners)])
    dense = np.vstack([dense, p3])
    smooth = gaussian_filter1d(dense, 25.0, axis=0, mode="nearest")
    smooth[0], smooth[-1] = p0, p3
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(smooth, axis=0), axis=1))])
    n = max(3, round(arc[-1] / rng.uniform(*step)))
    s = np.linspace(0.0, arc[-1], n)
    guided = np.stack([np.interp(s, arc, smooth[:, j]) for j in range(2)], axis=1)
    jitter = gaussian_filter1d(rng.normal(0.0, noise * 3.0, (n, 2)), 3.0, axis=0)
    jitter -= np.linspace(jitter[0], jitter[-1], n)  # the ends stay on the robot's path
    return i_cut, guided + jitter, i_con, amp


def synthetic_samples(task: Task, n: int, rng: np.random.Generator, side: float | None = None) -> list[Sample]:
    """*n* corrected samples of the task's nominal line by one synthetic user (one detour side per user).

    Arm 2 of the dual task is steered by the user's other hand: the same detour mirrored into its frame
    (its frame is arm 1's turned 180° about z), with its own amplitude and jitter.
    """
    side = float(rng.choice([-1.0, 1.0])) if side is None else side
    out = []
    for _ in range(n):
        arms: dict[str, Sample] = {}
        cut = con = None
        for arm in task.arms:
            original = arm.line(task.n_points)
            start, end = np.asarray(arm.start), np.asarray(arm.end)
            # work in arm 1's orientation (from +y to −y), then map back
            flip = 1.0 if end[1] < start[1] else -1.0
            centre = np.array([start[0], 0.0])
            canon = (original - centre) * flip + centre
            if cut is None or con is None:
                cut, guided, con, _ = synthetic_correction(canon, rng, side)
            else:  # arm 2: arm 1's indices
                cut, guided, con, _ = synthetic_correction(canon, rng, side, cut=(cut, cut), connect=(con, con))
            arms[arm.arm] = Sample.from_correction(original, cut, (guided - centre) * flip + centre, con)
        out.append(Sample.of_arms(arms) if len(arms) > 1 else arms[task.arms[0].arm])
    return out


# --- tables ----------------------------------------------------------------------------------------------------

_TABLE_IDS = {"al": 2, "hgal": 3, "hgal_trials": 4}


def user_samples(
    task: Task,
    n: int,
    rng: np.random.Generator,
    familiarity: float | Sequence[float] = 1.0,
    habit: int | None = None,
) -> list[Sample]:
    """*n* corrections by one synthetic user of :mod:`wamrt.backends.user.model` (the same person the skeleton
    source renders), trial k at ``familiarity[k]`` (0: first time, 1: practised).

    The user's *habit* is the side (±1) they pass the first bottle on (S-shaped corrections: the last bottle on
    the other side; both arms alike in their own frames); by default it is drawn first from *rng*, ±1 alike. A
    novice mirrors it in some trials (``Skill.switch_p``). Every arm reconnects at the FSM's one I_con."""
    from wamrt.backends.user.model import corrected_sample, skill_at

    if isinstance(familiarity, Sequence | np.ndarray):
        levels = [float(f) for f in familiarity]
    else:
        levels = [float(familiarity)] * n
    side = int(rng.choice([-1, 1])) if habit is None else habit
    out = []
    for f in levels[:n]:
        per_arm = {}
        for arm, cs in corrected_sample(task, skill_at(f), rng, habit=side).items():
            guided = np.vstack([cs.original[cs.cut], cs.modified])
            per_arm[arm] = Sample.from_correction(cs.original, cs.cut, guided, cs.connect)
        out.append(per_arm[task.arms[0].arm] if len(per_arm) == 1 else Sample.of_arms(per_arm))
    return out


def familiarity_curve(trials: int, rate: float = 0.25) -> list[float]:
    """How familiar a first-time user is at each trial: 1 − exp(−rate·k) (Table 1's growing familiarity)."""
    return [float(1.0 - np.exp(-rate * k)) for k in range(trials)]


PAPER_TABLE1_TRIALS = (5, 10, 15, 20)
# Table 1: the paper's one user, still learning the robot, gave an HGL trajectory of reward −1.127 after 5 trials
# (it knocked a bottle); a good single-arm path scores about −0.099 (docs/learning.md §7).
PAPER_TABLE1_NOVICE = -1.127
PAPER_GOOD_PATH = -0.099
USER_SHARE = 10  # simulated users per job of hgl_reward_table (fixed: the numbers do not depend on the workers)


def _hgl_users(job: dict[str, Any]) -> dict[str, Any]:
    """HGL after each N of ``trials`` for some users (a job of :func:`hgl_reward_table`; a worker runs it)."""
    task = task_by_name(job["task"])
    variant: Variant = job["variant"]
    trials: list[int] = job["trials"]
    rows = []
    for seed in job["seeds"]:
        samples = user_samples(task, max(trials), np.random.default_rng(seed), familiarity_curve(max(trials)))
        rewards = geometric_rewards(samples, task)  # each sample's eq. 5, the same for every prefix
        for n in trials:
            r = variant.hgl(samples[:n], task, rewards[:n])
            rows.append((n, r.reward, r.success, float(np.mean(r.sample_rewards))))
    return {"rows": rows}


def hgl_reward_table(
    task: Task | str,
    trials: Sequence[int] = PAPER_TABLE1_TRIALS,
    sims: int = 100,
    seed: int = 0,
    variant: Variant = WAMRT,
    workers: int | Executor = 1,
) -> dict[str, Any]:
    """Table 1: HGL's reward after N trials of a novice synthetic user (:func:`familiarity_curve`), ``sims``
    users. A user's first N trials are the same for every N and every variant (the prefix of one seeded run)."""
    task = task_by_name(task) if isinstance(task, str) else task
    t0 = time.perf_counter()
    seeds = np.random.SeedSequence([seed, 1, len(task.arms)]).spawn(sims)
    jobs = [
        {
            "task": task.name,
            "variant": variant,
            "trials": [int(n) for n in trials],
            "seeds": seeds[i : i + USER_SHARE],
            "cost": sum(trials),
        }
        for i in range(0, sims, USER_SHARE)
    ]
    got = [row for g in _pool_map(_hgl_users, jobs, workers) for row in g["rows"]]
    rows = []
    for n in trials:
        mine = [g for g in got if g[0] == n]
        rewards = np.array([g[1] for g in mine])
        rows.append(
            {
                "trials": int(n),
                "hgl_reward": float(rewards.mean()),
                "hgl_reward_sd": float(rewards.std()),
                "hgl_reward_median": float(np.median(rewards)),
                "success_pct": 100.0 * float(np.mean([g[2] for g in mine])),
                "mean_sample_reward": float(np.mean([g[3] for g in mine])),
                "paper": PAPER_TABLE1_NOVICE if n == 5 and task.name == "single" else None,
            }
        )
    return {
        "table": 1,
        "method": "HGL",
        "task": task.name,
        "variant": variant.name,
        "variant_settings": variant.describe(),
        "sims": sims,
        "seed": seed,
        "rows": rows,
        "paper": {"novice_after_5": PAPER_TABLE1_NOVICE, "good_path": PAPER_GOOD_PATH},
        "seconds": time.perf_counter() - t0,
    }


SHARE = 25  # simulations per job: every row is split into fixed shares (not the worker count), each seeded
# from its own SeedSequence child, so rows spread over workers and the numbers do not depend on how many there are


def _row_seed(seed: int, table: str, task: Task, k: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, _TABLE_IDS[table], len(task.arms), k])


def _shares(sims: int) -> list[tuple[int, int]]:
    """The fixed shares of a row's simulations: [0, 25), [25, 50), ..."""
    return [(s0, min(s0 + SHARE, sims)) for s0 in range(0, sims, SHARE)]


def _share_seeds(row: np.random.SeedSequence, sims: int) -> list[np.random.SeedSequence]:
    """One SeedSequence child of the row's seed per share (the row's own seed is not used directly)."""
    return row.spawn(len(_shares(sims)))


def _al_cost(sims: int, k: int, updates: int, arms: int) -> float:
    """A job's estimated cost in µs (only its order matters): rollouts × arms plus a per-update overhead."""
    return sims * updates * (k * arms + 30.0)


def _run_share(job: dict[str, Any]) -> dict[str, Any]:
    """One share of a table row: ``sims`` simulations with K rollouts per update (runs in a worker process)."""
    task = task_by_name(job["task"])
    config = replace(job["config"], rollouts=job["k"], updates=job["updates"])
    t0, c0 = time.perf_counter(), time.process_time()
    res = al(task, config, job["seed"], job["sims"], job.get("mean"), job.get("cov"))
    return {
        "success": res.success.tolist(),
        "reward": res.reward.tolist(),
        "seconds": time.perf_counter() - t0,
        "cpu_seconds": time.process_time() - c0,  # this process (BLAS threads included)
    }


def _merge_row(k: int, parts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A row from its shares, in share order."""
    success = np.concatenate([p["success"] for p in parts]).astype(bool)
    reward = np.concatenate([p["reward"] for p in parts])
    return {
        "rollouts": k,
        "success": 100.0 * float(success.mean()),
        "reward": float(reward.mean()),
        "reward_best": float(reward.max()),
        "seconds": float(sum(p["seconds"] for p in parts)),  # summed over the shares (they may run in parallel)
        "cpu_seconds": float(sum(p["cpu_seconds"] for p in parts)),
        "shares": len(parts),
    }


def _hgl_starts(job: dict[str, Any]) -> dict[str, Any]:
    """HGL on synthetic users' samples and HGAL's initial Gaussians for some simulations (a share).

    ``familiarity``: the user's level per trial (a list), or one level for every trial."""
    task = task_by_name(job["task"])
    c0 = time.process_time()
    options: HGLOptions = job.get("hgl_options", {})
    means, covs, success, rewards = [], [], [], []
    for seed in job["seeds"]:
        samples = user_samples(task, job["trials"], np.random.default_rng(seed), job.get("familiarity", 1.0))
        first = hgl(samples, task, job["hgl_epsilon"], **options)
        mean, cov = hgal_init(task, samples, first, job["config"])
        means.append(mean)
        covs.append(cov)
        success.append(first.success)
        rewards.append(first.reward)
    cpu = [time.process_time() - c0]
    return {"mean": np.stack(means), "cov": np.stack(covs), "success": success, "reward": rewards, "cpu": cpu}


def _run_hgal_share(job: dict[str, Any]) -> dict[str, Any]:
    """Table 3 for one share of simulations: each simulation's novice user makes max(N) corrections once; for
    every N, HGL on the first N of them and HGAL's start (HGL is recomputed per N), then AL for the share's
    simulations from those starts, seeded per (N, share)."""
    task = task_by_name(job["task"])
    trials: list[int] = job["trials"]
    options: HGLOptions = job["hgl_options"]
    config: ALConfig = job["config"]
    t0, c0 = time.perf_counter(), time.process_time()
    most = max(trials)
    per_n: dict[int, dict[str, list[Any]]] = {
        n: {"mean": [], "cov": [], "hgl_success": [], "hgl_reward": []} for n in trials
    }
    for seed in job["seeds"]:
        samples = user_samples(task, most, np.random.default_rng(seed), familiarity_curve(most, job["rate"]))
        rewards = geometric_rewards(samples, task)  # each sample's eq. 5, the same for every prefix
        memo: AlignMemo = {}  # the warps of segments that a longer prefix leaves as they were
        for n in trials:
            first = hgl(samples[:n], task, job["hgl_epsilon"], rewards=rewards[:n], memo=memo, **options)
            mean, cov = hgal_init(task, samples[:n], first, config)
            got = per_n[n]
            got["mean"].append(mean)
            got["cov"].append(cov)
            got["hgl_success"].append(bool(first.success))
            got["hgl_reward"].append(float(first.reward))
    hgl_wall, hgl_cpu = time.perf_counter() - t0, time.process_time() - c0
    out: dict[str, Any] = {"hgl_seconds": hgl_wall, "hgl_cpu_seconds": hgl_cpu, "rows": {}}
    for n in trials:
        got = per_n[n]
        part = _run_share(
            {
                "task": job["task"],
                "k": job["k"],
                "sims": len(job["seeds"]),
                "updates": job["updates"],
                "config": config,
                "seed": job["al_seeds"][n],
                "mean": np.stack(got["mean"]),
                "cov": np.stack(got["cov"]),
            }
        )
        out["rows"][n] = {**part, "hgl_success": got["hgl_success"], "hgl_reward": got["hgl_reward"]}
    return out


def _dispatch(job: dict[str, Any]) -> Any:
    """Run a job of any table (its ``run`` names the function; picklable by reference)."""
    return job["run"](job)


def warm_up() -> None:
    """Load (or compile, the first time on a machine) the compiled rollout kernel, alignment, normals and REPS
    loops, and keep freed memory mapped (:mod:`.heap`)."""
    from . import alignment, batch, normals, reps

    heap.keep_freed_memory()
    batch.warm_up()
    alignment.warm_up()
    normals.warm_up()
    reps.warm_up()


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[Executor | None]:
    """A process pool of *workers* (None for one) whose workers run BLAS single-threaded and start by loading the
    compiled kernels (:func:`warm_up`); reuse it across tables."""
    if workers <= 1:
        heap.keep_freed_memory()  # this process runs the jobs
        yield None
        return
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {k: os.environ.get(k) for k in names}
    os.environ.update({k: "1" for k in names})  # read by each spawned worker when it imports numpy
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=warm_up) as pool:
            yield pool
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _pool_map(fn: Any, jobs: list[dict[str, Any]], workers: int | Executor) -> list[dict[str, Any]]:
    """``map(fn, jobs)`` in this process, or over a pool (an executor, or a worker count for a pool of its own);
    the costliest jobs go first."""
    if isinstance(workers, int):
        if workers <= 1 or len(jobs) <= 1:
            return [fn(j) for j in jobs]
        with worker_pool(workers) as pool:
            assert pool is not None  # workers > 1: a pool
            return _pool_map(fn, jobs, pool)
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i].get("cost", 0))
    done = dict(zip(order, workers.map(fn, [jobs[i] for i in order]), strict=True))
    return [done[i] for i in range(len(jobs))]


@dataclass(eq=False)
class TablePlan:
    """A table as jobs for a pool and the function that makes its document from their results (in job order);
    plans from several tables can share one pool map (:func:`run_plans`), costliest job first."""

    jobs: list[dict[str, Any]]
    finish: Callable[[list[Any]], dict[str, Any]]


def run_plans(plans: Sequence[TablePlan], workers: int | Executor = 1) -> list[dict[str, Any]]:
    """Every plan's jobs in one map over *workers* (costliest first), then each plan's document."""
    t0 = time.perf_counter()
    jobs = [j for plan in plans for j in plan.jobs]
    got = _pool_map(_dispatch, jobs, workers)
    docs, i = [], 0
    for plan in plans:
        docs.append(plan.finish(got[i : i + len(plan.jobs)]))
        i += len(plan.jobs)
    wall = time.perf_counter() - t0
    for doc in docs:
        doc.setdefault("seconds", wall)
    return docs


def _al_jobs(
    task: Task,
    table: str,
    rollouts: Sequence[int],
    sims: int,
    updates: int,
    seed: int,
    config: ALConfig,
    starts: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    jobs = []
    for k in rollouts:
        seeds = _share_seeds(_row_seed(seed, table, task, int(k)), sims)
        for (s0, s1), share_seed in zip(_shares(sims), seeds, strict=True):
            job = {
                "run": _run_share,
                "task": task.name,
                "k": int(k),
                "sims": s1 - s0,
                "updates": updates,
                "config": config,
                "seed": share_seed,
                "cost": _al_cost(s1 - s0, int(k), updates, len(task.arms)),
            }
            if starts is not None:
                job.update(mean=starts["mean"][s0:s1], cov=starts["cov"][s0:s1])
            jobs.append(job)
    return jobs


def _al_rows(rollouts: Sequence[int], sims: int, got: list[Any]) -> list[dict[str, Any]]:
    n = len(_shares(sims))
    return [_merge_row(int(k), got[i * n : (i + 1) * n]) for i, k in enumerate(rollouts)]


def al_success_plan(
    task: Task | str,
    rollouts: Sequence[int] = PAPER_ROLLOUTS,
    sims: int = 100,
    updates: int = 100,
    seed: int = 0,
    config: ALConfig = ALConfig(),  # noqa: B008 - frozen
    variant: Variant | None = None,
) -> TablePlan:
    """:func:`al_success_table` as a :class:`TablePlan`."""
    task = task_by_name(task) if isinstance(task, str) else task
    config = variant.al_config() if variant is not None else config
    rollouts = [int(k) for k in rollouts]

    def finish(got: list[Any]) -> dict[str, Any]:
        named = {"variant": variant.name, "variant_settings": variant.describe()} if variant is not None else {}
        return {
            "table": 2,
            "method": "AL",
            "task": task.name,
            **named,
            "sims": sims,
            "updates": updates,
            "seed": seed,
            "share": SHARE,
            "config": _config_doc(config),
            "rows": _al_rows(rollouts, sims, got),
            "paper": _paper(task, rollouts),
        }

    return TablePlan(_al_jobs(task, "al", rollouts, sims, updates, seed, config), finish)


def al_success_table(
    task: Task | str,
    rollouts: Sequence[int] = PAPER_ROLLOUTS,
    sims: int = 100,
    updates: int = 100,
    seed: int = 0,
    config: ALConfig = ALConfig(),  # noqa: B008 - frozen
    workers: int | Executor = 1,
    variant: Variant | None = None,
) -> dict[str, Any]:
    """Table 2: AL success (% of ``sims`` simulations) after ``updates`` REPS updates, per rollouts per update.

    Each row runs in shares of :data:`SHARE` simulations, seeded from the row's SeedSequence children (so the
    numbers do not depend on ``workers``). With ``variant`` its AL settings replace ``config`` and the document
    names it."""
    return run_plans([al_success_plan(task, rollouts, sims, updates, seed, config, variant)], workers)[0]


def hgal_success_plan(
    task: Task | str,
    trials: Sequence[int] = PAPER_TRIALS,
    sims: int = 100,
    updates: int = TABLE3_UPDATES,
    rollouts: int = TABLE3_ROLLOUTS,
    seed: int = 0,
    variant: Variant = WAMRT,
    familiarity_rate: float = 0.25,
) -> TablePlan:
    """:func:`hgal_success_table` as a :class:`TablePlan`."""
    task = task_by_name(task) if isinstance(task, str) else task
    config = variant.al_config(rollouts, updates)
    trials = [int(n) for n in trials]
    users = np.random.SeedSequence([seed, 34, len(task.arms)]).spawn(sims)  # one user per simulation
    al_seeds = {n: _share_seeds(_row_seed(seed, "hgal_trials", task, n), sims) for n in trials}
    arms = len(task.arms)
    jobs = [
        {
            "run": _run_hgal_share,
            "task": task.name,
            "seeds": users[s0:s1],
            "trials": trials,
            "rate": familiarity_rate,
            "config": config,
            "hgl_epsilon": variant.hgl_epsilon,
            "hgl_options": variant.hgl_options(),
            "k": rollouts,
            "updates": updates,
            "al_seeds": {n: al_seeds[n][i] for n in trials},
            # HGL: about 2 ms per sample and arm; then one AL run per N
            "cost": (s1 - s0) * (2000.0 * arms * sum(trials))
            + len(trials) * _al_cost(s1 - s0, rollouts, updates, arms),
        }
        for i, (s0, s1) in enumerate(_shares(sims))
    ]
    paper = dict(zip(PAPER_TRIALS, PAPER_TABLE3.get(task.name, ()), strict=True))

    def finish(got: list[Any]) -> dict[str, Any]:
        rows = []
        for n in trials:
            parts = [g["rows"][n] for g in got]
            row = _merge_row(rollouts, parts)
            hgl_success = np.concatenate([p["hgl_success"] for p in parts])
            hgl_reward = np.concatenate([p["hgl_reward"] for p in parts])
            row.update(
                trials=n,
                hgl_success=100.0 * float(hgl_success.mean()),
                hgl_reward=float(hgl_reward.mean()),
                paper=paper.get(n),
            )
            rows.append(row)
        return {
            "table": 3,
            "method": "HGAL",
            "design": "N = HGL rollouts (novice user trials); AL fixed",
            "task": task.name,
            "variant": variant.name,
            "variant_settings": variant.describe(),
            "sims": sims,
            "updates": updates,
            "rollouts": rollouts,
            "seed": seed,
            "share": SHARE,
            "familiarity_rate": familiarity_rate,
            "config": _config_doc(config),
            "rows": rows,
            "paper": {n: paper[n] for n in trials if n in paper} or None,
            "hgl_seconds": float(sum(g["hgl_seconds"] for g in got)),  # summed over the shares
            "hgl_cpu_seconds": float(sum(g["hgl_cpu_seconds"] for g in got)),
        }

    return TablePlan(jobs, finish)


def hgal_success_table(
    task: Task | str,
    trials: Sequence[int] = PAPER_TRIALS,
    sims: int = 100,
    updates: int = TABLE3_UPDATES,
    rollouts: int = TABLE3_ROLLOUTS,
    seed: int = 0,
    variant: Variant = WAMRT,
    workers: int | Executor = 1,
    familiarity_rate: float = 0.25,
) -> dict[str, Any]:
    """Table 3 as the paper designed it: HGAL success per N = the number of HGL rollouts (user trials).

    Per simulation one novice synthetic user (Table 1's :func:`familiarity_curve`) makes N corrections; HGL
    merges them and AL continues for ``updates`` × ``rollouts`` (the paper: 100 × 20) from
    :func:`~wamrt.learning.al.hgal_init`, all in ``variant``. A simulation's user is the same for every N (the
    N = 5 samples are the first five of the N = 10 ones: one run of max(N) trials, HGL recomputed per N) and for
    every variant; HGL alone is reported beside. Jobs are shares of :data:`SHARE` simulations (HGL for every N,
    then AL per N seeded from that row's SeedSequence child for the share), independent of ``workers``.
    """
    plan = hgal_success_plan(task, trials, sims, updates, rollouts, seed, variant, familiarity_rate)
    return run_plans([plan], workers)[0]


def paper_tables_plans(
    variant: Variant,
    sims: int = 100,
    tasks: Sequence[str] = ("single", "dual"),
    seed: int = 0,
    updates: int = 100,
    rollouts: Sequence[int] = PAPER_ROLLOUTS,
    trials: Sequence[int] = PAPER_TRIALS,
) -> list[TablePlan]:
    """Tables 2 and 3 in the paper's design for *tasks* in one variant, as plans for one pool map."""
    plans = [al_success_plan(t, rollouts, sims, updates, seed, variant=variant) for t in tasks]
    plans += [hgal_success_plan(t, trials, sims, TABLE3_UPDATES, TABLE3_ROLLOUTS, seed, variant) for t in tasks]
    return plans


def hgal_rollouts_table(
    task: Task | str,
    rollouts: Sequence[int] = PAPER_ROLLOUTS,
    sims: int = 100,
    updates: int = 100,
    seed: int = 0,
    trials: int = 5,
    config: ALConfig = ALConfig(),  # noqa: B008 - frozen
    hgl_epsilon: float = 0.5,
    workers: int | Executor = 1,
) -> dict[str, Any]:
    """HGAL success per AL rollouts per update (not the paper's Table 3): per simulation a practised synthetic
    user makes ``trials`` corrections, HGL merges them (wamrt's defaults) and AL continues from the HGL result
    (:func:`wamrt.learning.al.hgal_init`). HGL and every row run in fixed shares of :data:`SHARE` simulations."""
    task = task_by_name(task) if isinstance(task, str) else task
    t0 = time.perf_counter()
    seeds = np.random.SeedSequence([seed, 33, len(task.arms)]).spawn(sims)
    jobs = [
        {
            "run": _hgl_starts,
            "task": task.name,
            "seeds": seeds[s0:s1],
            "trials": trials,
            "config": config,
            "hgl_epsilon": hgl_epsilon,
            "cost": s1 - s0,
        }
        for s0, s1 in _shares(sims)
    ]
    got = _pool_map(_dispatch, jobs, workers)
    starts = {key: np.concatenate([g[key] for g in got]) for key in ("mean", "cov", "success", "reward")}
    hgl_cpu = float(sum(sum(g["cpu"]) for g in got))
    t_hgl = time.perf_counter() - t0
    rows = _al_rows(
        rollouts,
        sims,
        _pool_map(_dispatch, _al_jobs(task, "hgal", rollouts, sims, updates, seed, config, starts), workers),
    )
    return {
        "table": "3-rollouts",
        "method": "HGAL",
        "task": task.name,
        "sims": sims,
        "updates": updates,
        "seed": seed,
        "trials": trials,
        "share": SHARE,
        "config": _config_doc(config),
        "rows": rows,
        "hgl_success": 100.0 * float(np.mean(starts["success"])),
        "hgl_reward": float(np.mean(starts["reward"])),
        "hgl_seconds": t_hgl,
        "hgl_cpu_seconds": hgl_cpu,
        "seconds": time.perf_counter() - t0,
    }


def _paper(task: Task, rollouts: Sequence[int]) -> dict[int, int] | None:
    ref = dict(zip(PAPER_ROLLOUTS, PAPER_TABLE2.get(task.name, ()), strict=False))
    return {k: ref[k] for k in rollouts if k in ref} or None


def _config_doc(config: ALConfig) -> dict[str, Any]:
    doc = asdict(config)
    doc.pop("rollouts")
    doc.pop("updates")
    return doc
