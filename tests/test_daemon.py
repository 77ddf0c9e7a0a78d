"""``wamrt run`` as its own process: typed exchange with another process, systemd protocol, SIGTERM."""

from __future__ import annotations

import asyncio
import signal
import time

import msgspec
import zenoh
from conftest import Daemon

from wamrt import keys
from wamrt.bus import Bus
from wamrt.config import ZenohConfig
from wamrt.messages import NodeState, Ping, SystemStatus, encoding_of
from wamrt.session import tool_config

ECHO = '[[nodes]]\nname = "system"\nkind = "system"\n[[nodes]]\nname = "echo"\nkind = "helpers.nodes:Echo"\n'


def client_config(d: Daemon) -> zenoh.Config:
    return tool_config(ZenohConfig(listen=[d.endpoint]))


async def test_two_processes_exchange_typed_messages(start_daemon) -> None:
    d = start_daemon(nodes=ECHO)
    async with await Bus.open(client_config(d)) as bus:
        pongs = bus.subscribe("wamrt/test/test/pong", Ping)
        states = bus.subscribe(keys.node_state("test", "echo"), NodeState)
        pub = bus.publisher("wamrt/test/test/ping", Ping)
        async with asyncio.timeout(10):  # the echo node subscribes once it runs; resend until it answers
            while pongs.pending() == 0:
                pub.put(Ping(seq=0))
                await asyncio.sleep(0.05)
        pongs.latest()
        for i in range(1, 51):
            pub.put(Ping(seq=i, t_ns=time.monotonic_ns(), pad="p" * 100))
            r = await pongs.recv(timeout=5)
            assert r.msg == Ping(seq=i, t_ns=r.msg.t_ns, pad="p" * 100)
        state = (await states.recv(timeout=5)).msg
        assert state.node == "echo" and state.phase == "running" and state.kind == "helpers.nodes:Echo"
    assert d.stop() == 0


async def test_undecodable_payload_from_another_process_is_counted_and_survived(start_daemon) -> None:
    d = start_daemon(nodes=ECHO)
    async with await Bus.open(client_config(d)) as bus:
        pongs = bus.subscribe("wamrt/test/test/pong", Ping)
        async with asyncio.timeout(10):
            while pongs.pending() == 0:
                bus.publisher("wamrt/test/test/ping", Ping).put(Ping(seq=0))
                await asyncio.sleep(0.05)
        enc = zenoh.Encoding(encoding_of(Ping))
        bus.session.put("wamrt/test/test/ping", b"\xff garbage", encoding=enc)
        bus.session.put("wamrt/test/test/ping", msgspec.json.encode(Ping(seq=99)), encoding=enc)
        async with asyncio.timeout(10):
            while (await pongs.recv()).msg.seq != 99:
                pass
        (reply,) = await bus.get(keys.system_status("test"), SystemStatus, timeout=5)
        (stats,) = [s for s in reply.msg.subscriptions if s.key == "wamrt/test/test/ping"]
        assert stats.undecodable == 1 and stats.received >= 2
        assert {n.node: n.phase for n in reply.msg.nodes} == {"system": "running", "echo": "running"}
    assert d.stop() == 0
    assert "wamrt/test/test/ping: undecodable payload" in d.stderr()


def test_sigterm_stops_gracefully_with_systemd_notifications(start_daemon, notify_socket) -> None:
    d = start_daemon(nodes=ECHO, WATCHDOG_USEC="400000")
    ready = notify_socket.messages[-1][1]
    assert ready["READY"] == "1" and "2/2 nodes running" in ready["STATUS"]
    pets = [notify_socket.wait_for("WATCHDOG", "1", timeout=5) for _ in range(3)]
    assert len(pets) == 3
    d.proc.send_signal(signal.SIGTERM)
    stopping = notify_socket.wait_for("STOPPING", "1", timeout=10)
    assert "signal SIGTERM" in stopping["STATUS"]
    assert d.proc.wait(20) == 0
    err = d.stderr()
    assert "Traceback" not in err and "stopping: signal SIGTERM" in err


def test_sigint_also_stops_cleanly(start_daemon) -> None:
    d = start_daemon()
    d.proc.send_signal(signal.SIGINT)
    assert d.proc.wait(20) == 0


STALLING = (
    '[[nodes]]\nname = "arm"\nkind = "helpers.nodes:Recorder"\nstall_timeout_s = 0.5\noptions = { stall = true }\n'
)


def test_watchdog_is_not_petted_while_a_node_stalls(start_daemon, notify_socket) -> None:
    d = start_daemon(nodes=STALLING, WATCHDOG_USEC="300000")
    # The node stops beating after its first tick; within its stall timeout the pets must stop.
    status = notify_socket.wait_for("STATUS", timeout=10)
    while "stalled" not in status.get("STATUS", ""):
        status = notify_socket.wait_for("STATUS", timeout=10)
    stalled_at = notify_socket.messages[-1][0]
    deadline = stalled_at + 1.5  # five watchdog periods of 0.15 s
    while (left := deadline - time.monotonic()) > 0:
        fields = notify_socket.recv(left)
        assert not fields or "WATCHDOG" not in fields, "watchdog petted while a node is stalled"
    assert d.stop() == 0


def test_critical_node_failure_exits_nonzero_for_systemd_to_restart(start_daemon, notify_socket) -> None:
    nodes = (
        '[[nodes]]\nname = "arm"\nkind = "helpers.nodes:Recorder"\n'
        'restart = { policy = "on-failure", max_restarts = 1, delay_s = 0.05 }\n'
        "options = { fail_after = 2 }\n"
    )
    d = start_daemon(nodes=nodes)
    stopping = notify_socket.wait_for("STOPPING", "1", timeout=20)
    assert "critical node arm failed" in stopping["STATUS"]
    assert d.proc.wait(20) == 1
    assert "node arm restarting" in d.stderr()
