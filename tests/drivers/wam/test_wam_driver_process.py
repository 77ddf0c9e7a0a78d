"""The WAM driver node in real time against ``wamrt emulate`` (MuJoCo) in its own process, over the
socketcand server: the daemon's shape (the driver next to asyncio and zenoh in this process)."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import signal
import time
from collections.abc import AsyncIterator, Callable

import numpy as np
from conftest import EMULATE_RT, free_port

from wamrt import keys
from wamrt.bus import Bus, Subscription
from wamrt.messages import ArmCommand, ArmState, DirectionalPoint, PendantCommand, SafetyStatus
from wamrt.rig import launch
from wamrt.rig.configs import driver_config
from wamrt.runtime import Runtime

RIG = "emu"
TARGET = np.array([0.45, 0.3, 0.15])  # robot frame, task height, clear of the bottles


class Driver:
    def __init__(self, runtime: Runtime, bus: Bus, states: Subscription[ArmState]) -> None:
        self.runtime = runtime
        self.bus = bus
        self.states = states
        self.seq = itertools.count(1)  # this session's target stream: one source, seq rising across streams

    async def state(self) -> ArmState:
        self.states.latest()  # drop what is queued: the next one is fresh
        return (await self.states.recv(timeout=5)).msg

    async def until(self, what, timeout: float) -> ArmState:  # type: ignore[no-untyped-def]
        async with asyncio.timeout(timeout):  # states may pause meanwhile (a node restarting)
            while True:
                self.states.latest()
                if what(s := (await self.states.recv(timeout=timeout)).msg):
                    return s

    async def pendant(self, action: str, timeout: float = 15.0) -> None:
        """Press a pendant button; asked again until the emulator answers (a restarted emulator is reached
        only once this session's zenoh link to it has come back, which retries with back-off)."""
        key = keys.arm(RIG, "arm1", "pendant")
        async with asyncio.timeout(timeout):
            while not await self.bus.get(key, SafetyStatus, payload=PendantCommand(action=action), timeout=1.0):  # type: ignore[arg-type]
                await asyncio.sleep(0.1)  # back-off between tries: no queryable reachable answers at once

    async def activate(self) -> ArmState:
        await self.until(lambda s: s.phase == "waiting", 30)  # start-up completed, waiting for Shift-activate
        await self.pendant("activate")
        return await self.until(lambda s: s.safety == "ACTIVE", 5)

    def point(self, p: np.ndarray, source: str = "test") -> DirectionalPoint:
        """*p* as this session's next directional point: numbered, stamped now."""
        x, y, z = (float(v) for v in p)
        return DirectionalPoint(x=x, y=y, z=z, seq=next(self.seq), stamp=time.time(), source=source)

    async def command(self, action: str) -> tuple[ArmState | None, str | None]:
        replies = await self.bus.get(
            keys.arm(RIG, "arm1", "command"),
            ArmState,
            payload=ArmCommand(action=action),
            timeout=30,  # type: ignore[arg-type]
        )
        assert len(replies) == 1, replies
        return replies[0].msg, replies[0].error

    async def stream(
        self, points: np.ndarray, rate: float = 10.0, until: Callable[[ArmState], bool] | None = None
    ) -> list[ArmState]:
        """Directional points at *rate* Hz; the arm's state after each (stopping early once *until* holds)."""
        pub = self.bus.publisher(keys.arm(RIG, "arm1", "target"), DirectionalPoint)
        out = []
        try:
            for p in points:
                pub.put(self.point(p))
                await asyncio.sleep(1.0 / rate)
                s = await self.state()
                assert s.fault is None and s.safety == "ACTIVE", (s.fault, s.message, s.loop)
                out.append(s)
                if until is not None and until(s):
                    break
        finally:
            pub.close()
        return out


@contextlib.asynccontextmanager
async def driver_against(emu_endpoint: str, can_port: int) -> AsyncIterator[Driver]:
    cfg = driver_config(RIG, {"arm1": can_port}, connect=[emu_endpoint])
    async with launch.hosted(cfg, ready_timeout=20) as host:
        yield Driver(host.runtime, host.bus, host.bus.subscribe(keys.arm(RIG, "arm1", "state"), ArmState, maxsize=4))


def emulator(start_daemon, *extra: str, port: int | None = None, can_port: int | None = None):  # type: ignore[no-untyped-def]
    can_port = can_port or free_port()
    command = ("emulate", "--port", str(can_port), *EMULATE_RT, *extra)
    return start_daemon(command=command, rig=RIG, port=port), can_port


@contextlib.contextmanager
def emulator_log_on_failure(emu):  # type: ignore[no-untyped-def]
    try:
        yield
    except AssertionError as err:
        emu.proc.send_signal(signal.SIGTERM)
        lines = [x for x in emu.stderr().splitlines() if "wamrt.emulator" in x]
        raise AssertionError(f"{err}\nemulator log:\n" + "\n".join(lines[-10:])) from None


async def test_start_up_hold_target_stream_and_estop_recovery(start_daemon) -> None:
    emu, can_port = emulator(start_daemon)
    with emulator_log_on_failure(emu):
        await start_up_hold_target_stream_and_estop_recovery(emu, can_port)


async def start_up_hold_target_stream_and_estop_recovery(emu, can_port: int) -> None:  # type: ignore[no-untyped-def]
    async with driver_against(emu.endpoint, can_port) as drv:
        await drv.activate()
        await asyncio.sleep(0.5)  # the wrist sagged while braked: the loop takes it back first
        q0 = np.array((await drv.state()).q)
        await asyncio.sleep(1.0)
        s = await drv.state()
        assert np.abs(np.array(s.q) - q0).max() < 0.01, "holds against gravity"
        assert s.loop["cycles"] > 0 and s.loop["period_p50_ms"] > 0

        # a Cartesian target, streamed until the arm is within 5 mm (about 7 s from home; 20 s at most), then 2 s
        states = await drv.stream(
            np.tile(TARGET, (200, 1)), until=lambda s: np.linalg.norm(np.array(s.tool) - TARGET) < 0.005
        )
        states += await drv.stream(np.tile(TARGET, (20, 1)))
        errors = [np.linalg.norm(np.array(x.tool) - TARGET) for x in states]
        assert min(errors[-20:]) < 0.005, f"within 5 mm (as the driver's encoders see it): {errors[-5:]}"

        # a 10 Hz stream along the task line, shifted clear of the bottles (x = 0.62 m), y from 0.3 to -0.3
        line = np.column_stack([np.full(60, 0.62), np.linspace(0.3, -0.3, 60), np.full(60, 0.15)])
        approach = await drv.stream(np.tile(line[0], (40, 1)))
        assert np.linalg.norm(np.array(approach[-1].tool) - line[0]) < 0.01
        followed = await drv.stream(line)
        lag = [np.linalg.norm(np.array(x.tool)[:2] - p[:2]) for x, p in zip(followed, line, strict=True)]
        assert np.median(lag) < 0.05, f"follows the stream (median lag {np.median(lag):.3f} m)"
        assert max(abs(x.tool[2] - 0.15) for x in followed) < 0.02  # at the task height all along

        await drv.pendant("estop")  # E-stop: reported, the loop stops applying torques
        s = await drv.until(lambda s: s.safety == "ESTOP", 5)
        assert "E-stop" in s.message or "E-stop" in (s.fault or ""), (s.message, s.fault)
        for action in ("release", "home", "idle"):  # recovery: release the button, arm home by hand, Shift-idle
            await drv.pendant(action)
        replies = await drv.bus.get(
            keys.arm(RIG, "arm1", "command"), ArmState, payload=ArmCommand(action="recover"), timeout=30
        )
        assert replies and replies[0].msg is not None, replies
        await drv.activate()
        s = await drv.until(lambda s: s.safety == "ACTIVE" and s.fault is None, 5)
        assert s.mode == "hold"


async def test_emulator_killed_faults_within_100_ms_and_the_driver_reconnects(start_daemon) -> None:
    """SIGKILL the emulator mid-loop: the driver stops commanding within 100 ms and reports the lost link;
    the node tries to reconnect (saying so on its state) until the emulator is back, runs start-up again,
    and the arm waits for Shift-activate and then holds, with nobody having touched the daemon."""
    emu, can_port = emulator(start_daemon)
    async with driver_against(emu.endpoint, can_port) as drv:
        await drv.activate()
        await asyncio.sleep(0.5)
        killed_at = time.time()
        emu.proc.send_signal(signal.SIGKILL)
        s = await drv.until(lambda s: s.fault is not None, 5)
        assert s.phase == "faulted" and s.tau == [0.0] * 7, s  # stopped commanding
        assert s.fault_at is not None and s.fault_at - killed_at <= 0.1 + 0.01, (s.fault, s.fault_at - killed_at)
        assert s.fault.startswith("CAN link lost"), s.fault
        emu.proc.wait(5)
        s = await drv.until(lambda s: "waiting for the arm" in s.message, 10)
        assert s.phase == "reconnecting" and s.fault.startswith("CAN link lost"), s

        emulator(start_daemon, port=emu.port, can_port=can_port)  # restarted where the daemon expects it
        s = await drv.activate()  # start-up ran again by itself; the operator's Shift-activate
        assert s.fault is None and s.phase == "running", s
        node = next(n for n in drv.runtime.supervisors if n.name == "wam-arm1")
        assert node.restarts == 0 and node.phase == "running", (node.restarts, node.last_error)  # no node failed
        q0 = np.array((await drv.state()).q)
        await asyncio.sleep(1.0)
        assert np.abs(np.array((await drv.state()).q) - q0).max() < 0.01, "holds against gravity again"


async def test_lossy_bus_the_arm_holds_and_the_misses_are_counted(start_daemon) -> None:
    """2 % of frames lost, 1 % damaged and 2 % delayed by 3 ms (more than the reply window) on the wire:
    fault injection in the emulator's socketcand hub."""
    emu, can_port = emulator(start_daemon, "--loss", "0.02", "--corrupt", "0.01", "--delay", "0.02", "--delay-ms", "3")
    async with driver_against(emu.endpoint, can_port) as drv:
        await drv.activate()
        await asyncio.sleep(1.0)
        q0 = np.array((await drv.state()).q)
        await asyncio.sleep(2.0)  # > 1 s: the loop statistics in the state are recomputed once a second
        s = await drv.state()
        assert s.fault is None and s.safety == "ACTIVE", (s.fault, s.message)
        assert np.abs(np.array(s.q) - q0).max() < 0.01  # still holds against gravity
        assert s.loop["missed_cycles"] > 0  # torques skipped on the cycles that lost a reply
        assert s.loop["late_replies"] > 0  # late replies were discarded, not taken for the next cycle's


# -- issue 16: activation, recover and the target stream, tried through zenoh ---------------------------------
ROGUE = np.array([0.6, -0.3, 0.15])  # where a second publisher would take the tool: the other side (y < 0)


async def test_activation_holds_against_a_flowing_stream_and_recover_needs_a_fault(start_daemon) -> None:
    """Points flow while the arm waits for Shift+Activate: the old intervention node's re-send (its last
    point at 10 Hz, unstamped) and a stream stamped before the activation. After Shift+Activate the arm holds
    where it is and counts them rejected; `recover` on an arm that runs is refused and changes nothing; a
    fresh stream (stamped after the edge) is then followed."""
    emu, can_port = emulator(start_daemon)
    with emulator_log_on_failure(emu):
        async with driver_against(emu.endpoint, can_port) as drv:
            await drv.until(lambda s: s.phase == "waiting", 30)
            pub = drv.bus.publisher(keys.arm(RIG, "arm1", "target"), DirectionalPoint)
            before, stop = time.time(), asyncio.Event()
            x, y, z = (float(v) for v in TARGET)

            async def resend() -> None:
                for k in itertools.count(1):
                    if stop.is_set():
                        return
                    pub.put(DirectionalPoint(x=x, y=y, z=z))  # unstamped, seq 0: the old re-send
                    pub.put(DirectionalPoint(x=x, y=y, z=z, seq=k, stamp=before, source="queued"))
                    await asyncio.sleep(0.1)  # the stream's rate

            task = asyncio.create_task(resend())
            try:
                s0 = await drv.activate()
                held = [await drv.state() for _ in range(120)]  # 2.4 s of states at 50 Hz
            finally:
                stop.set()
                await task
            tool0 = np.array(s0.tool)
            moved = max(np.linalg.norm(np.array(s.tool) - tool0) for s in held)
            assert moved < 0.01 and all(s.mode == "hold" and s.target_owner is None for s in held), moved
            last = held[-1]
            assert last.targets_rejected >= 30 and "before the activation edge" in last.target_rejection, last

            state, error = await drv.command("recover")  # nothing is faulted
            assert state is None and error is not None and "recover refused: the arm is not faulted" in error
            s = await drv.state()
            assert s.phase == "running" and s.safety == "ACTIVE" and s.fault is None, s
            assert np.linalg.norm(np.array(s.tool) - tool0) < 0.01  # the loop was not restarted under it

            followed = await drv.stream(np.tile(TARGET, (30, 1)))  # a fresh stream: followed
            assert followed[-1].mode == "follow" and followed[-1].target_owner == "test", followed[-1]
            assert np.linalg.norm(np.array(followed[-1].tool) - tool0) > 0.05  # on its way (from home: 3 s)
            if "memory" in s.realtime:  # the unit's promise kept, or the refusal shown (item 11)
                assert s.realtime.endswith("memory locked") or "memory not locked: " in s.realtime, s.realtime


async def test_one_owner_steers_and_a_second_publisher_is_rejected_and_counted(start_daemon) -> None:
    """Two publishers interleave fresh, well-formed streams towards opposite sides of the table: the arm
    stays with the first (the stream's owner) and never heads for the second, whose points are counted
    rejected. When the owner stops, the second one at 5 Hz cannot keep the target fresh: the arm goes stale
    and holds. An owner's replayed point is refused; `hold` releases the stream, and the second publisher
    may then take it."""
    emu, can_port = emulator(start_daemon)
    with emulator_log_on_failure(emu):
        async with driver_against(emu.endpoint, can_port) as drv:
            await drv.activate()
            pub = drv.bus.publisher(keys.arm(RIG, "arm1", "target"), DirectionalPoint)
            for _ in range(200):  # the owner alone first: from home to its target (about 7 s), 20 s at most
                pub.put(drv.point(TARGET, source="owner"))
                await asyncio.sleep(0.1)  # the stream's rate
                s = await drv.state()
                if np.linalg.norm(np.array(s.tool) - TARGET) < 0.01:
                    break
            assert np.linalg.norm(np.array(s.tool) - TARGET) < 0.02 and s.target_owner == "owner", s
            states = []
            for _ in range(40):  # 4 s: owner and rogue in turn
                pub.put(drv.point(TARGET, source="owner"))
                pub.put(drv.point(ROGUE, source="rogue"))
                await asyncio.sleep(0.1)  # the streams' rate
                states.append(await drv.state())
            s = states[-1]
            assert s.fault is None and s.mode == "follow" and s.target_owner == "owner", s
            gaps = [float(np.linalg.norm(np.array(x.tool) - TARGET)) for x in states]
            assert max(gaps) < 0.02, gaps  # never towards the rogue's point, 0.6 m away
            assert s.targets_rejected >= 35 and "not the stream's owner: rogue while owner steers" in s.target_rejection

            replay = drv.point(TARGET, source="owner")
            pub.put(replay)
            pub.put(replay)  # the same seq again
            for _ in range(10):  # the owner stops; the rogue goes on at 5 Hz
                pub.put(drv.point(ROGUE, source="rogue"))
                await asyncio.sleep(0.2)  # the rogue's rate
            s = await drv.until(lambda s: s.stale_target, 5)
            tool = np.array(s.tool)
            for _ in range(5):
                pub.put(drv.point(ROGUE, source="rogue"))
                await asyncio.sleep(0.2)
            s = await drv.state()
            assert s.stale_target and s.target_owner == "owner", s
            assert np.linalg.norm(np.array(s.tool) - tool) < 0.005, "the stale arm holds"
            assert s.targets_rejected >= 35 + 15 + 1

            state, error = await drv.command("hold")  # the operator releases the stream
            assert error is None and state is not None and state.target_owner is None, (state, error)
            pub.put(drv.point(ROGUE, source="rogue"))
            s = await drv.until(lambda s: s.target_owner == "rogue", 5)
            assert s.mode == "follow" and s.fault is None, s
