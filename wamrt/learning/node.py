"""The ``learner`` node: learn requests over zenoh, answered by a worker process.

Queryables ``wamrt/{rig}/learner/learn`` (any worker) and ``wamrt/{rig}/learner/<node>/learn`` (this one)
take a :class:`LearnRequest`; the node reads the samples from the trajectory store, runs HGL, AL or HGAL
(:func:`wamrt.learning.worker.learn`) in a ``spawn`` worker process (never in the daemon's process), stores
the learned trajectory (kind ``learned``) and replies with its :class:`TrajectoryRecord`. Progress goes to
``wamrt/{rig}/learner/progress``. HGL (and HGAL's start) weights each sample by the reward its record
holds, measured on the arm (tool path and knocked bottles), and falls back to the geometric eq. 5 of its
points for a record without one (no emulator reported the scene): logged, one line naming those samples, and
reported per sample in the reply and the ``done`` progress (``sample_weights``: reward, ``reward_source``
measured or geometric, weight). A measured reward that is not a finite number ≤ 0 fails the request with an
error naming the sample. A worker process that dies mid-request (killed, out of memory) is
reported in the error reply and the progress message, a fresh process takes the next request, and the
request can simply be sent again. Several learner nodes (on several hosts) may serve one rig.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import multiprocessing
import time
from typing import Any

import msgspec
import numpy as np

from wamrt import keys
from wamrt.bus import Request
from wamrt.errors import WamrtError
from wamrt.learning.options import LearnerOptions
from wamrt.learning.worker import learn, start_worker
from wamrt.messages import (
    LearnProgress,
    LearnRequest,
    LearnState,
    SampleWeight,
    TrajectoryArm,
    TrajectoryRecord,
)
from wamrt.node import Node
from wamrt.task import task as task_by_name
from wamrt.trajectories.store import TrajectoryStore, new_id


def sample_weights(ids: list[str], out: dict[str, Any]) -> list[SampleWeight]:
    """How each sample was weighted, from a worker's result (HGL, HGAL; none for AL, which uses no sample)."""
    if not out["reward_source"]:
        return []
    per_sample = (out["sample_rewards"], out["reward_source"], out["weights"], out["geometric_rewards"])
    return [
        SampleWeight(id=i, reward=r, reward_source=src, weight=p, geometric_reward=g)
        for i, r, src, p, g in zip(ids, *per_sample, strict=True)
    ]


class LearnerNode(Node[LearnerOptions]):
    kind = "learner"
    pool: concurrent.futures.ProcessPoolExecutor | None = None  # made on the first request

    async def configure(self) -> None:
        self.store = TrajectoryStore.for_config(self.ctx.config, self.ctx.options.store_dir)
        self.ctx.on_stop(lambda: asyncio.to_thread(self.store.release))  # after the pool is gone (stop)
        self.served = 0

    def _pool(self) -> concurrent.futures.ProcessPoolExecutor:
        if self.pool is None:
            spawn = multiprocessing.get_context("spawn")
            self.pool = concurrent.futures.ProcessPoolExecutor(
                self.ctx.options.workers, mp_context=spawn, initializer=start_worker
            )
        return self.pool

    async def start(self) -> None:
        rig, bus = self.ctx.rig, self.ctx.bus
        self.any_q = bus.queryable(keys.learner(rig, "learn"), LearnRequest, complete=True)
        self.own_q = bus.queryable(keys.learner(rig, f"{self.ctx.name}/learn"), LearnRequest)
        self.progress = bus.publisher(keys.learner(rig, "progress"), LearnProgress)

    def _say(
        self,
        req: LearnRequest,
        state: LearnState,
        t0: float,
        detail: str = "",
        result: str | None = None,
        weights: list[SampleWeight] | None = None,
    ) -> None:
        self.progress.put(
            LearnProgress(
                id=req.id,
                worker=self.ctx.name,
                state=state,
                method=req.method,
                detail=detail,
                elapsed_s=time.monotonic() - t0,
                result=result,
                stamp=time.time(),
                sample_weights=weights or [],
            )
        )

    def _samples(self, req: LearnRequest) -> tuple[list[str], list[dict], list[dict[str, Any]], dict[str, str]]:
        """The samples' ids, arms (builtins), measured rewards (``id``, ``reward``: None when not measured),
        and the files the listing of every sample skipped (name → why; none when the request names them)."""
        skipped: dict[str, str] = {}
        if req.samples:
            records = [self.store.load(i) for i in req.samples]
        else:
            records = [r for r in self.store.records("sample") if r.task == req.task]
            skipped = dict(self.store.skip_reasons)
        arms, measured = [], []
        for r in records:
            if r.kind != "sample" or r.task != req.task:
                raise WamrtError(f"{r.id} is a {r.kind} of the {r.task} task, not a sample of the {req.task} task")
            arms.append({name: msgspec.to_builtins(a) for name, a in r.arms.items()})
            measured.append({"id": r.id, "reward": r.reward})
        return [r.id for r in records], arms, measured, skipped

    async def _learn(self, req: Request[LearnRequest]) -> TrajectoryRecord:
        msg = req.msg or LearnRequest()
        if not msg.id:
            msg = msgspec.structs.replace(msg, id=new_id("learn"))
        t0 = time.monotonic()
        try:
            ids, arms, measured, skipped = await asyncio.to_thread(self._samples, msg)
        except WamrtError as err:  # an unknown or unreadable sample, a record of another kind or task
            self._say(msg, "failed", t0, str(err))
            raise WamrtError(f"learn {msg.id}: {err}") from None
        unread = ""
        if skipped:
            unread = f"; skipped {len(skipped)} unreadable file(s): " + "; ".join(
                f"{k}: {v}" for k, v in skipped.items()
            )
            self.log.warning("learn %s: not learning from %s", msg.id, unread.removeprefix("; skipped "))
        self._say(msg, "running", t0, f"{msg.method} on {len(ids)} samples{unread}")
        loop = asyncio.get_running_loop()
        try:
            fut = loop.run_in_executor(self._pool(), learn, msgspec.to_builtins(msg), arms, measured)
            out = await asyncio.wait_for(fut, self.ctx.options.timeout_s)
        except concurrent.futures.process.BrokenProcessPool:
            self.pool = None  # the next request gets a fresh worker process
            why = "the worker process died mid-request; send the request again"
            self._say(msg, "failed", t0, why)
            raise WamrtError(f"learn {msg.id}: {why}") from None
        except Exception as err:
            self._say(msg, "failed", t0, f"{type(err).__name__}: {err}")
            raise WamrtError(f"learn {msg.id}: {type(err).__name__}: {err}") from None
        height = task_by_name(msg.task).height
        weights = sample_weights(ids, out)
        fell_back = [w.id for w in weights if w.reward_source == "geometric"]
        if fell_back:
            self.log.warning(
                "learn %s: no measured reward for %s (no emulator reported the scene): weighted by the "
                "geometric eq. 5 reward of their commanded points",
                msg.id,
                ", ".join(fell_back),
            )
        weighted = (
            f"; samples weighted by {len(weights) - len(fell_back)} measured and {len(fell_back)} geometric rewards"
            if weights
            else ""
        )
        rec = TrajectoryRecord(
            id=new_id("learned"),
            kind="learned",
            source="learned",
            task=msg.task,
            created=time.time(),
            arms={
                k: TrajectoryArm(points=np.column_stack([np.asarray(v), np.full(len(v), height)]).round(6).tolist())
                for k, v in out["trajectories"].items()
            },
            reward=out["reward"],
            path_length=None,
            knocked=None,
            method=msg.method,
            parents=ids,
            note=f"{msg.method}: eq. 5 reward {out['reward']:.4f} (geometric), success {out['success']}, "
            f"{out['seconds']:.2f} s, seed {msg.seed}{weighted}{unread}",
            sample_weights=weights,
        )
        if await asyncio.to_thread(self.store.keep, rec) is None and rec.id in self.store.rejected:
            why = self.store.rejected[rec.id]  # non-finite or malformed: logged whole by the store, never retried
            self._say(msg, "failed", t0, why)
            raise WamrtError(f"learn {msg.id}: {why}")
        if rec.id in self.store.pending:  # a full disk: kept in memory, retried
            retry = self.ctx.options.retry_save_s
            rec = msgspec.structs.replace(
                rec,
                note=f"{rec.note}; NOT SAVED YET ({self.store.last_error}): "
                f"kept in memory and retried every {retry:g} s",
            )
        self.served += 1
        self._say(msg, "done", t0, rec.note, rec.id, weights)
        return rec

    async def _retry_saves(self) -> None:
        async for _ in self.ctx.every(self.ctx.options.retry_save_s):
            if self.store.pending:
                await asyncio.to_thread(self.store.flush)

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.any_q.serve(self._learn, concurrency=self.ctx.options.workers))
            tg.create_task(self.own_q.serve(self._learn, concurrency=self.ctx.options.workers))
            tg.create_task(self._retry_saves())

    async def stop(self) -> None:
        pool, self.pool = self.pool, None
        if pool is not None:
            # A request still running is abandoned (its requester gets no reply and may ask again): the
            # workers are terminated, then the pool is joined, so that none of its processes or semaphores
            # outlives the node.
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
            await asyncio.to_thread(pool.shutdown, wait=True, cancel_futures=True)
