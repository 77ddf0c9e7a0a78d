"""The learner node in a daemon of its own, asked over zenoh from this process."""

from __future__ import annotations

import asyncio
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from helpers.samples import store_samples

from wamrt.bus import Bus
from wamrt.config import ZenohConfig
from wamrt.learning.reward import evaluate
from wamrt.messages import LearnProgress, LearnRequest, TrajectoryRecord
from wamrt.session import tool_config
from wamrt.task import SINGLE
from wamrt.trajectories.store import TrajectoryStore

NODES = """
[[nodes]]
name = "learner-a"
kind = "learner"
"""


def daemon(start_daemon, state_dir: Path):  # type: ignore[no-untyped-def]
    return start_daemon(nodes=NODES, extra=f'[runtime]\nstate_dir = "{state_dir}"\n')


async def test_hgl_request_from_another_process(start_daemon, tmp_path: Path) -> None:
    ids = store_samples(tmp_path)
    d = daemon(start_daemon, tmp_path)
    async with await Bus.open(tool_config(ZenohConfig(connect=[d.endpoint]))) as bus:
        progress = bus.subscribe("wamrt/test/learner/progress", LearnProgress, maxsize=16)
        replies = await bus.get(
            "wamrt/test/learner/learn",
            TrajectoryRecord,
            timeout=60,
            target="best",
            payload=LearnRequest(method="HGL", id="req-1"),
        )
        assert len(replies) == 1 and replies[0].msg is not None, replies
        rec = replies[0].msg
        assert rec.kind == "learned" and rec.method == "HGL" and sorted(rec.parents) == sorted(ids)
        learned = np.array(rec.arms["arm1"].points)
        terms = evaluate(SINGLE, {"arm1": learned[:, :2]})
        assert bool(terms.success) and abs(float(terms.reward) - rec.reward) < 1e-6  # B = 0 (points stored to 1 µm)
        assert TrajectoryStore(tmp_path).load(rec.id) == rec  # stored
        # these samples were never run on an emulator: each weighted by its geometric reward, and said so
        assert [w.id for w in rec.sample_weights] == rec.parents
        assert {w.reward_source for w in rec.sample_weights} == {"geometric"}
        assert sum(w.weight for w in rec.sample_weights) == pytest.approx(1.0)
        states = []
        async with asyncio.timeout(5):
            while "done" not in states:
                states.append((await progress.recv()).msg.state)
        assert states[0] == "running"


def children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out.append(int(entry.name))
    return out


def spawned_workers(pid: int) -> list[int]:
    return [c for c in children(pid) if "spawn" in Path(f"/proc/{c}/cmdline").read_text()]


async def test_a_worker_that_dies_mid_request_is_reported_and_the_retry_succeeds(start_daemon, tmp_path: Path) -> None:
    store_samples(tmp_path, 3)
    d = daemon(start_daemon, tmp_path)
    async with await Bus.open(tool_config(ZenohConfig(connect=[d.endpoint]))) as bus:
        progress = bus.subscribe("wamrt/test/learner/progress", LearnProgress, maxsize=16)
        long = LearnRequest(method="AL", rollouts=2000, updates=100000, id="slow")  # would take hours
        query = asyncio.create_task(bus.get("wamrt/test/learner/learn", TrajectoryRecord, payload=long, timeout=60))
        async with asyncio.timeout(30):
            while (await progress.recv()).msg.state != "running":
                pass
            while not (workers := spawned_workers(d.proc.pid)):  # the pool starts its process with the job
                await asyncio.sleep(0.05)
        for w in workers:
            os.kill(w, signal.SIGKILL)
        replies = await query
        assert len(replies) == 1 and replies[0].msg is None and "worker process died" in replies[0].error, replies
        retry = await bus.get(
            "wamrt/test/learner/learn", TrajectoryRecord, timeout=60, payload=LearnRequest(method="HGL", id="retry")
        )
        assert retry and retry[0].msg is not None and retry[0].msg.method == "HGL", retry


async def test_a_full_disk_keeps_the_learned_result_until_it_can_be_written(start_daemon, small_fs) -> None:
    """The state directory on a real tmpfs that is full: the learner still answers (saying the result is not
    saved yet), keeps it in memory, and writes it by itself once there is room; the daemon stays up."""
    store_samples(small_fs.path, 3)
    d = daemon(start_daemon, small_fs.path)
    async with await Bus.open(tool_config(ZenohConfig(connect=[d.endpoint]))) as bus:
        small_fs.fill()
        replies = await bus.get(
            "wamrt/test/learner/learn", TrajectoryRecord, timeout=60, payload=LearnRequest(method="HGL", id="full")
        )
        assert len(replies) == 1 and replies[0].msg is not None, replies
        rec = replies[0].msg
        assert "NOT SAVED YET" in rec.note and "No space left on device" in rec.note, rec.note
        path = TrajectoryStore(small_fs.path).path(rec.id)
        assert not path.exists()
        small_fs.free()
        async with asyncio.timeout(20):
            while not path.exists():
                await asyncio.sleep(0.1)
        assert TrajectoryStore(small_fs.path).load(rec.id).arms == rec.arms
        assert d.proc.poll() is None  # the daemon is up


async def test_workers_do_not_outlive_a_killed_daemon(start_daemon, tmp_path: Path) -> None:
    """SIGKILL the daemon (no clean stop): its learner worker process notices and exits, no orphan stays."""
    store_samples(tmp_path, 3)
    d = daemon(start_daemon, tmp_path)
    async with await Bus.open(tool_config(ZenohConfig(connect=[d.endpoint]))) as bus:
        replies = await bus.get(
            "wamrt/test/learner/learn", TrajectoryRecord, timeout=60, payload=LearnRequest(method="HGL", id="w")
        )
        assert replies and replies[0].msg is not None, replies
    workers = spawned_workers(d.proc.pid)
    assert workers, "the pool keeps its worker process between requests"
    d.proc.kill()
    d.proc.wait(5)
    async with asyncio.timeout(10):
        while any(Path(f"/proc/{w}").exists() and "spawn" in Path(f"/proc/{w}/cmdline").read_text() for w in workers):
            await asyncio.sleep(0.1)
