"""The 500 Hz control loop (DESIGN.md §5, puck-protocol.md §11), in its own thread.

Each cycle: GET P to group 4, the packed replies of every puck against a deadline, joint positions (p2jp)
and a filtered velocity, the controller, joint torques → puck units (saturated to ±8191), the two
packed-torque frames. Missing replies skip the torque frames; ``max_bad_cycles`` consecutive bad cycles
fault the arm to idle. The safety module's MODE is polled every ``sm_poll_cycles`` (E-stop, Shift-idle,
Shift-activate). Paced by absolute monotonic deadlines (sleep, then a short spin), never by asyncio.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from wamrt.aio import set_fifo
from wamrt.drivers.puck import frames
from wamrt.drivers.puck.ids import SAFETY_ID, Group, reply_id
from wamrt.drivers.puck.properties import SafetyMode
from wamrt.drivers.wam.control import filter_velocity
from wamrt.drivers.wam.puckbus import PuckBus
from wamrt.drivers.wam.startup import ArmInfo

log = logging.getLogger("wamrt.wam")

STALL_REPORT_S = 0.02  # a period this long is logged with the other threads' stacks
Event = Callable[[str, str], None]  # (kind, text): "fault", "estop", "idle", "active", "recovered"


class Controller(Protocol):
    def update(self, q: np.ndarray, qd: np.ndarray, dt: float, active: bool) -> np.ndarray:
        """Joint torques [N·m] for this cycle; *active* is False while the pucks ignore torques."""
        ...


@dataclass
class LoopStats:
    nominal: float = 0.002  # the loop's period [s]
    cycles: int = 0
    overruns: int = 0
    missed_cycles: int = 0  # cycles without every reply (torques skipped)
    late_replies: int = 0  # position replies that came after their cycle's deadline (discarded)
    periods: deque[float] = field(default_factory=lambda: deque(maxlen=5000))
    latencies: deque[float] = field(default_factory=lambda: deque(maxlen=5000))  # GET P → last reply
    cpu_s: float = 0.0
    wall_s: float = 0.0

    def summary(self) -> dict[str, float]:
        def pct(xs: deque[float], p: float) -> float:
            return float(np.percentile(np.fromiter(xs, float), p)) if xs else 0.0

        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "missed_cycles": self.missed_cycles,
            "late_replies": self.late_replies,
            "period_p50_ms": pct(self.periods, 50) * 1e3,
            "period_p99_ms": pct(self.periods, 99) * 1e3,
            "period_max_ms": (max(self.periods) if self.periods else 0.0) * 1e3,
            "period_error_p99_ms": (
                float(np.percentile(np.abs(np.fromiter(self.periods, float) - self.nominal), 99)) * 1e3
                if self.periods else 0.0
            ),
            "overrun_fraction": self.overruns / self.cycles if self.cycles else 0.0,
            "latency_p50_ms": pct(self.latencies, 50) * 1e3,
            "latency_p99_ms": pct(self.latencies, 99) * 1e3,
            "cpu_share": self.cpu_s / self.wall_s if self.wall_s else 0.0,
        }


@dataclass
class Snapshot:
    """The latest state of the arm, for publishing (copied under the loop's lock)."""

    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    safety: SafetyMode
    fault: str | None
    stamp: float


class ControlLoop:
    """Runs the cycle on *pb* for the arm *info* found at start-up, with *controller*."""

    def __init__(
        self,
        pb: PuckBus,
        info: ArmInfo,
        controller: Controller,
        *,
        period: float = 0.002,
        reply_window: float = 0.0014,
        max_bad_cycles: int = 50,
        sm_poll_cycles: int = 25,
        # Velocity low-pass [rad/s]. libbarrett filters at 180 rad/s; with this loop's one-cycle delay that
        # phase lag made the light wrist (J5-J7) oscillate at ~20 Hz on the emulated arm: 1000 is stable.
        velocity_omega: float = 1000.0,
        fifo_priority: int | None = None,
        spin: float = 0.0,  # busy-wait this long before each deadline; only with the arm in another process:
        # a spinning thread holds the GIL and starves an in-process emulator (runtime.md §7)
        on_event: Event | None = None,
    ) -> None:
        self.pb = pb
        self.info = info
        self.controller = controller
        self.period = period
        self.reply_window = reply_window
        self.max_bad_cycles = max_bad_cycles
        self.sm_poll_cycles = sm_poll_cycles
        self.velocity_omega = velocity_omega
        self.fifo_priority = fifo_priority
        self.spin = spin
        self.on_event = on_event or (lambda kind, text: log.info("%s: %s", kind, text))
        self.stats = LoopStats(nominal=period)
        self.safety = SafetyMode.IDLE
        self.fault: str | None = None
        self.link_lost = False  # the fault is the CAN link itself: nothing answers, or the socket failed
        self.fault_at: float | None = None  # wall-clock time (time.time()) of the fault
        self._n = info.dof
        self._ids = {pb.position_id(i) for i in range(1, self._n + 1)}
        self._order = [pb.position_id(i) for i in range(1, self._n + 1)]
        self._sm_reply = reply_id(SAFETY_ID)
        self._sm_mode_pid = info.safety.pid("MODE")
        self._lock = threading.Lock()
        self._snapshot = Snapshot(np.zeros(self._n), np.zeros(self._n), np.zeros(self._n), self.safety, None, 0.0)
        self._q_prev: np.ndarray | None = None
        self._t_prev: float | None = None
        self._qd = np.zeros(self._n)
        self._bad = 0
        self._seen_at_good = 0  # pb.frames_seen at the last good cycle
        self._last_start: float | None = None
        self._stall_reported = -1e9
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"wam-loop-{pb.name}", daemon=True)

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> None:
        gc.callbacks.append(self._on_gc)
        self._thread.start()

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        """Time the interpreter's garbage collections: a long one holds the GIL against the loop."""
        if phase == "start":
            self._gc_started = time.perf_counter()
            return
        took = time.perf_counter() - getattr(self, "_gc_started", time.perf_counter())
        if took > 0.005:
            log.warning("garbage collection of generation %d took %.1f ms (%d collected)", info.get("generation", -1),
                        took * 1e3, info.get("collected", 0))  # fmt: skip

    def stop(self, timeout: float = 1.0) -> None:
        with contextlib.suppress(ValueError):
            gc.callbacks.remove(self._on_gc)
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def snapshot(self) -> Snapshot:
        with self._lock:
            return self._snapshot

    # -- the cycle ----------------------------------------------------------------------------------
    def _run(self) -> None:
        set_fifo(self.fifo_priority, "the control loop")
        deadline = time.monotonic()
        cpu0, wall0 = time.thread_time(), time.monotonic()
        try:
            while not self._stop.is_set() and not self.link_lost:  # a dead link: the node reconnects
                start = time.monotonic()
                if self._last_start is not None:
                    self.stats.periods.append(start - self._last_start)
                    if start - self._last_start > STALL_REPORT_S:
                        self._report_stall(start - self._last_start)
                self._last_start = start
                self.cycle(start, start + self.reply_window)
                deadline += self.period
                now = time.monotonic()
                if now > deadline:
                    self.stats.overruns += 1
                    deadline = now  # no burst to catch up
                else:
                    if deadline - now > self.spin:
                        time.sleep(deadline - now - self.spin)
                    while time.monotonic() < deadline:
                        pass
        except Exception as err:  # a bug or a dead bus must not leave the arm commanded
            if self.pb.link_error is not None:
                self.link_lost = True
                self._fault(f"CAN link lost: {self.pb.link_error}")
            else:
                self._fault(f"control loop stopped: {type(err).__name__}: {err}")
                log.exception("control loop failed")
        finally:
            self.stats.cpu_s = time.thread_time() - cpu0
            self.stats.wall_s = time.monotonic() - wall0

    def _report_stall(self, period: float) -> None:
        """Log a late cycle with where this process's other threads are: the GIL holder that kept the loop
        waiting (or the whole process descheduled) shows up here. At most one report per second."""
        now = time.monotonic()
        if now - self._stall_reported < 1.0:
            return
        self._stall_reported = now
        me = threading.get_ident()
        names = {t.ident: t.name for t in threading.enumerate()}
        where = []
        for ident, frame in sys._current_frames().items():
            if ident != me:
                stack = reversed(traceback.extract_stack(frame, limit=3))
                calls = " < ".join(f"{f.name} ({Path(f.filename).name}:{f.lineno})" for f in stack)
                where.append(f"{names.get(ident, ident)}: {calls}")
        log.warning("control loop stalled: a %.1f ms period; other threads: %s", period * 1e3, "; ".join(where))

    def cycle(self, now: float, reply_deadline: float) -> bool:
        """One control cycle at time *now* (the loop's clock), waiting for replies until *reply_deadline*
        (monotonic). The thread calls it every period; lock-stepped simulations call it themselves.
        Returns whether every position reply came."""
        q, got_all, latency = self._positions(reply_deadline)
        if got_all:
            self._bad = 0
            self._seen_at_good = self.pb.frames_seen
            # The time between the samples, not the nominal period: a late cycle must not read as speed.
            dt = self.period if self._t_prev is None else max(now - self._t_prev, 1e-4)
            if self._q_prev is None or dt > 0.05:
                self._qd = np.zeros(self._n)
            else:
                self._qd = filter_velocity(self._q_prev, q, self._qd, dt, self.velocity_omega)
            self._q_prev, self._t_prev = q, now
            self.stats.latencies.append(latency)
            active = self.safety == SafetyMode.ACTIVE and self.fault is None
            tau = self.controller.update(q, self._qd, dt, active)
            if self.fault is None:
                self._send_torques(tau)
            with self._lock:
                self._snapshot = Snapshot(q, self._qd.copy(), tau, self.safety, self.fault, time.time())
        else:
            self.stats.missed_cycles += 1
            self._bad += 1
            if self._bad == self.max_bad_cycles and self.fault is None:
                if self.pb.link_error is not None or self.pb.frames_seen == self._seen_at_good:
                    self.link_lost = True
                    why = self.pb.link_error or "no frame from any node"
                    self._fault(f"CAN link lost: {why} for {self._bad} cycles")
                else:
                    self._fault(f"{self._bad} consecutive cycles without every position reply")
        self._poll_safety()
        self.stats.cycles += 1
        return got_all

    def _positions(self, reply_deadline: float) -> tuple[np.ndarray, bool, float]:
        while self.pb.pump(0.0):  # a reply that came after last cycle's deadline must not pass for this one
            pass
        for i in self._ids:
            buf = self.pb.buffers[i]
            self.stats.late_replies += len(buf)
            buf.clear()
        sent = time.monotonic()
        self.pb.request_positions(self.info.p_id)
        got = self.pb.read_until(self._ids, reply_deadline)
        latency = time.monotonic() - sent
        if len(got) < self._n:
            return np.zeros(self._n), False, latency
        try:
            counts = np.array([frames.decode_position(got[i])[0] for i in self._order], dtype=float)
        except frames.FrameError as err:
            log.warning("bad position reply: %s", err)
            return np.zeros(self._n), False, latency
        return self.info.transforms.counts_to_joint(counts), True, latency

    def _send_torques(self, tau: np.ndarray) -> None:
        clamp = self.info.torque_clamp
        pt = [max(-clamp, min(clamp, frames.saturate_torque(v))) for v in self.info.transforms.j2pt @ tau]
        self.pb.send_torques(Group.LOWER_WAM, pt[:4], self.info.t_id)
        if self._n == 7:
            self.pb.send_torques(Group.UPPER_WAM, pt[4:], self.info.t_id)

    def _poll_safety(self) -> None:
        buf = self.pb.buffers[self._sm_reply]
        while buf:
            try:
                prop, value = frames.decode_reply(buf.popleft())
            except frames.FrameError:
                continue
            if prop == self._sm_mode_pid and value in (0, 1, 2):
                self._safety_changed(SafetyMode(value))
        if self.stats.cycles % self.sm_poll_cycles == 0:
            self.pb.send(SAFETY_ID, frames.encode_get(self._sm_mode_pid))

    def _safety_changed(self, mode: SafetyMode) -> None:
        if mode == self.safety:
            return
        previous, self.safety = self.safety, mode
        if mode == SafetyMode.ESTOP:
            self.on_event("estop", "E-stop: the safety module removed motor power")
        elif mode == SafetyMode.IDLE:
            why = "Shift-idle or a safety fault" if previous == SafetyMode.ACTIVE else "idle"
            self.on_event("idle", f"safety module IDLE ({why}): pucks not in torque mode")
        else:
            self.on_event("active", "safety module ACTIVE: torques applied")

    def _fault(self, why: str) -> None:
        """Stop commanding: zero torques, ask the safety module to idle the arm, report."""
        if self.safety == SafetyMode.ESTOP and not why.startswith("E-stop"):
            why = f"E-stop: {why}"  # the pucks lost power with the motors
        self.fault, self.fault_at = why, time.time()
        try:
            self._send_torques(np.zeros(self._n))
            self.pb.send(SAFETY_ID, frames.encode_set(self._sm_mode_pid, int(SafetyMode.IDLE)))
        except Exception as err:  # the bus itself may be what failed
            log.warning("could not idle the arm after the fault: %s", err)
        with self._lock:
            s = self._snapshot
            self._snapshot = Snapshot(s.q, s.qd, np.zeros(self._n), self.safety, why, time.time())
        self.on_event("fault", why)
