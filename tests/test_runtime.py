"""The runtime hosting nodes in this process: order, restarts, failures, stalls, state on the bus."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable

import pytest
from conftest import free_port
from helpers.nodes import Recorder

from wamrt import keys
from wamrt.bus import Bus
from wamrt.config import Config, NodeConfig, RestartPolicy, ZenohConfig
from wamrt.messages import NodeState
from wamrt.runtime import Runtime
from wamrt.session import tool_config

FAST = RestartPolicy(policy="on-failure", max_restarts=2, delay_s=0.01, max_delay_s=0.04)


def node(name: str, critical: bool = True, restart: RestartPolicy = FAST, **options: object) -> NodeConfig:
    return NodeConfig(
        name=name,
        kind="helpers.nodes:Recorder",
        options=dict(options),
        restart=restart,
        critical=critical,
        stall_timeout_s=0.3,
    )


def config(*nodes: NodeConfig) -> Config:
    return Config(rig="rt", zenoh=ZenohConfig(listen=[f"tcp/127.0.0.1:{free_port()}"]), nodes=list(nodes))


@pytest.fixture(autouse=True)
def _clear_journal() -> None:
    Recorder.journal.clear()


@pytest.fixture
async def running() -> AsyncIterator[Callable[[Config], asyncio.Future[Runtime]]]:
    tasks: list[asyncio.Task[int]] = []

    async def start(cfg: Config) -> Runtime:
        rt = Runtime(cfg)
        tasks.append(asyncio.create_task(rt.run()))
        async with asyncio.timeout(10):
            while len(rt.supervisors) < len(cfg.nodes) or not all(s.came_up.is_set() for s in rt.supervisors):
                await asyncio.sleep(0.005)
        return rt

    yield start  # type: ignore[misc]
    for t in tasks:
        if not t.done():
            t.cancel()
        await asyncio.gather(t, return_exceptions=True)


async def wait_until(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.005)


async def test_nodes_start_in_order_and_stop_in_reverse(running) -> None:
    rt = await running(config(node("a"), node("b"), node("c")))
    assert [s.phase for s in rt.supervisors] == ["running"] * 3
    rt.request_stop("test")
    await wait_until(lambda: all(s.phase == "stopped" for s in rt.supervisors))
    starts = [e for e in Recorder.journal if e.endswith(":start")]
    stops = [e for e in Recorder.journal if e.endswith(":stop")]
    assert starts == ["a:start", "b:start", "c:start"]
    assert stops == ["c:stop", "b:stop", "a:stop"]
    assert (
        Recorder.journal.index("a:configure")
        < Recorder.journal.index("a:start")
        < Recorder.journal.index("b:configure")
    )


async def test_failing_node_is_restarted_then_fails_for_good_and_exits_nonzero() -> None:
    rt = Runtime(config(node("ok"), node("bad", fail_after=2)))
    code = await asyncio.wait_for(rt.run(), 20)
    bad = rt.supervisors[1]
    assert code == 1
    assert bad.phase == "failed" and bad.restarts == 2
    assert bad.last_error == "RuntimeError: failed on purpose after 2 ticks"
    assert Recorder.journal.count("bad:run") == 3  # first run + two restarts
    assert Recorder.journal.count("bad:stop") == 3  # stopped after each failure
    assert rt.supervisors[0].phase == "stopped"  # the daemon stopped the healthy node on its way out


async def test_non_critical_failure_leaves_the_daemon_running(running) -> None:
    never = RestartPolicy(policy="never")
    rt = await running(config(node("cam", critical=False, restart=never, fail_in="start"), node("arm")))
    await wait_until(lambda: rt.supervisors[0].phase == "failed")
    assert rt.supervisors[0].restarts == 0
    assert rt.supervisors[1].phase == "running" and not rt.stopping
    assert "cam failed" in rt.status_line()


async def test_stalled_node_makes_the_runtime_unhealthy(running) -> None:
    rt = await running(config(node("arm", stall=True), node("ok")))
    await wait_until(lambda: rt.supervisors[0].stalled())
    assert not rt.healthy()
    assert "arm stalled" in rt.status_line()
    assert not rt.supervisors[1].stalled()


async def test_states_are_published_and_queryable(running) -> None:
    cfg = config(node("a"), node("b"))
    rt = await running(cfg)
    async with await Bus.open(tool_config(cfg.zenoh)) as bus:
        sub = bus.subscribe(keys.node_state("rt", "*"), NodeState)
        seen = set()
        async with asyncio.timeout(10):
            while seen != {"a", "b"}:
                seen.add((await sub.recv()).msg.node)
        replies = await bus.get(keys.node_state("rt", "*"), NodeState)
        assert sorted(r.msg.node for r in replies) == ["a", "b"]
        assert all(r.msg.phase == "running" and r.msg.beats > 0 for r in replies)
        (only_b,) = await bus.get(keys.node_state("rt", "b"), NodeState)
        assert only_b.msg.node == "b"
        assert await bus.alive(keys.node_token("rt", "*")) == [keys.node_token("rt", n) for n in "ab"]
    rt.request_stop("test")


async def test_liveliness_token_goes_with_a_failed_node(running) -> None:
    cfg = config(node("flaky", critical=False, restart=RestartPolicy(policy="never"), fail_after=3), node("b"))
    rt = await running(cfg)
    async with await Bus.open(tool_config(cfg.zenoh)) as bus:
        await wait_until(lambda: rt.supervisors[0].phase == "failed")
        async with asyncio.timeout(5):
            while await bus.alive(keys.node_token("rt", "*")) != [keys.node_token("rt", "b")]:
                await asyncio.sleep(0.01)
        (state,) = await bus.get(keys.node_state("rt", "flaky"), NodeState)
        assert state.msg.phase == "failed" and "failed on purpose" in state.msg.last_error
