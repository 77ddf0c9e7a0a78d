"""One learn job, as a worker process runs it: samples in, the learned trajectory out (HGL, AL or HGAL).

Pure and picklable: plain lists in and out, so it runs in a ``spawn`` worker process that never shares the
daemon's event loop or GIL. Points are (x, y) in each arm's robot frame; the task height is added back by
the caller.

HGL (and HGAL's start) weights each sample by the reward measured on the arm when its record has one (the
intervention node's eq. 5 of the tool path the arm took and the bottles the scene saw knocked over), else by
the geometric eq. 5 of its commanded points; the result says which, per sample (:func:`sample_rewards`).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from wamrt.learning.al import ALConfig, al, generator, hgal_init
from wamrt.learning.hgl import geometric_rewards, hgl
from wamrt.learning.reward import evaluate
from wamrt.messages import RewardSource
from wamrt.sample import Sample
from wamrt.task import Task
from wamrt.task import task as task_by_name


def start_worker() -> None:
    """A learner worker's initializer: the numpy paths (``WAMRT_NO_JIT``; a learn request is one HGL or one
    20 × 100 AL, well under a second without numba, and the deployed units forbid its code generation anyway,
    so every rig runs the same code), and exit with the daemon (:func:`exit_with_parent`)."""
    os.environ["WAMRT_NO_JIT"] = "1"
    exit_with_parent()


def exit_with_parent(poll_s: float = 1.0) -> None:
    """A worker process's initializer: exit as soon as the daemon that started it is gone (SIGKILL, a crash),
    instead of living on as an orphan; a worker blocked on its job queue would otherwise never notice."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(0)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def plane_sample(a: dict[str, Any]) -> Sample:
    points, original = np.asarray(a["points"], dtype=float), np.asarray(a["original"], dtype=float)
    return Sample(points[:, :2], original[:, :2], int(a["cut"]), int(a["connect"]))


def samples_from(arms: list[dict[str, dict[str, Any]]]) -> list[Sample]:
    """Samples from plain per-arm dicts (points, original, cut, connect), in the horizontal plane."""
    out = []
    for rec in arms:
        per_arm = {name: plane_sample(a) for name, a in rec.items()}
        out.append(next(iter(per_arm.values())) if len(per_arm) == 1 else Sample.of_arms(per_arm))
    return out


def sample_rewards(
    task: Task, samples: Sequence[Sample], measured: Sequence[Mapping[str, Any]] | None = None
) -> tuple[np.ndarray, np.ndarray, list[RewardSource]]:
    """The reward each sample is weighted by (K,), its geometric eq. 5 reward (K,) and where the first came from.

    ``measured[k]``: sample k's record as builtins (``id``, ``reward``: the measured eq. 5 reward, None when
    no emulator reported the scene). A measured reward is used as it is; a missing one (or no ``measured``)
    falls back to the geometric reward of the sample's points. A measured reward that is not a finite number
    ≤ 0 (eq. 5 cannot give one) is a ValueError naming the sample.
    """
    geometric = geometric_rewards(samples, task)
    if measured is None:
        return geometric, geometric, ["geometric"] * len(samples)
    if len(measured) != len(samples):
        raise ValueError(f"{len(measured)} sample records for {len(samples)} samples")
    used = geometric.copy()
    sources: list[RewardSource] = []
    for k, m in enumerate(measured):
        value = m.get("reward")
        if value is None:
            sources.append("geometric")
            continue
        name = m.get("id") or f"#{k}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"sample {name}: measured reward {value!r} is not a number")
        r = float(value)
        if not math.isfinite(r) or r > 0:
            why = "not finite" if not math.isfinite(r) else "above 0, which eq. 5 (−α·D − B) cannot give"
            raise ValueError(f"sample {name}: measured reward {r!r} is {why}; fix or remove the record")
        used[k] = r
        sources.append("measured")
    return used, geometric, sources


def learn(
    request: dict[str, Any], arms: list[dict[str, dict[str, Any]]], measured: Sequence[Mapping[str, Any]] | None = None
) -> dict[str, Any]:
    """Run *request* (a LearnRequest as builtins) on the samples; the learned trajectory per arm and figures.

    ``measured``: the samples' records (``id``, ``reward``) in the order of *arms*, whose measured rewards HGL
    weights by (:func:`sample_rewards`; None: the geometric ones). The result lists, per sample, the rewards
    used (``sample_rewards``), their ``reward_source`` ("measured" or "geometric"), the ``geometric_rewards``
    and the REPS ``weights`` (HGL, HGAL; empty for AL, which uses no sample).
    """
    t0 = time.monotonic()
    task = task_by_name(request["task"])
    method = request["method"]
    samples = samples_from(arms)
    if method in ("HGL", "HGAL") and not samples:
        raise ValueError(f"{method} needs at least one corrected sample of the {task.name} task")
    rng = generator(int(request["seed"]))  # AL's stream (SFC64)
    config = ALConfig(rollouts=int(request["rollouts"]), updates=int(request["updates"]))
    epsilon = float(request["epsilon"])
    used = geometric = weights = np.zeros(0)
    sources: list[RewardSource] = []
    if method == "AL":
        res = al(task, config, rng)
        trajectories, curve = {k: v[0] for k, v in res.trajectories(task).items()}, res.curve[0].tolist()
    else:
        used, geometric, sources = sample_rewards(task, samples, measured)
        first = hgl(samples, task, epsilon, rewards=used)
        weights = first.weights
        if method == "HGL":
            trajectories, curve = first.trajectories, [float(np.mean(first.sample_rewards)), first.reward]
        else:  # HGAL: AL from the Gaussian the HGL merge implies, its covariance weighted as HGL weighted
            mean, cov = hgal_init(task, samples, first, config)
            res = al(task, config, rng, 1, mean, cov)
            trajectories, curve = {k: v[0] for k, v in res.trajectories(task).items()}, res.curve[0].tolist()
    terms = evaluate(task, trajectories)
    return {
        "trajectories": {k: np.asarray(v).tolist() for k, v in trajectories.items()},
        "reward": float(terms.reward),
        "success": bool(terms.success),
        "curve": [float(c) for c in curve],
        "seconds": time.monotonic() - t0,
        "sample_rewards": [float(r) for r in used],
        "geometric_rewards": [float(r) for r in geometric],
        "reward_source": sources,
        "weights": [float(p) for p in weights],
    }
