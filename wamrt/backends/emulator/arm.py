"""The emulated arm: pucks 1..n and the safety module on one CAN bus, driving a plant.

Like canopen's ``network.py``, the arm owns the bus side: it dispatches every frame by ID to the nodes
that accept it (their own ID or one of their groups), sends what they answer, and lets the other nodes
overhear what one node sends (the safety module hears the position replies and torque frames). Frames
go out through a ``send`` callable that a transport binding provides (``link.py``).

Thread-safe: frames may arrive on a reader thread while a clock thread advances the plant.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from wamrt.backends.emulator.node import EmulatedNode, Frame
from wamrt.backends.emulator.plant import JointDynamicsPlant, Plant
from wamrt.backends.emulator.puck import EmulatedPuck
from wamrt.backends.emulator.safety import EmulatedSafetyModule
from wamrt.drivers.puck.ids import SAFETY_ID, decode_id
from wamrt.drivers.puck.pendant import PendantState
from wamrt.drivers.puck.properties import SafetyMode
from wamrt.drivers.puck.units import Model, Transforms, dof
from wamrt.drivers.wam_params import arm_params

log = logging.getLogger("wamrt.emulator")

Send = Callable[[int, bytes], None]


class EmulatedArm:
    """A WAM (wam7w, wam7g or wam4) as its CAN bus sees it."""

    def __init__(
        self,
        model: Model = "wam7w",
        plant: Plant | None = None,
        *,
        vers: int = 200,
        safety_vers: int = 200,
        heartbeat_timeout: float = 0.05,
        wake_delay: float = 0.05,
        start_in_estop: bool = False,
        clock: Callable[[], float] = time.monotonic,
        send: Send | None = None,
    ) -> None:
        self.model: Model = model
        self.dof = dof(model)
        self.plant = plant or JointDynamicsPlant(model)
        self.clock = clock
        self.wake_delay = wake_delay
        self.start_in_estop = start_in_estop
        self.send: Send = send or (lambda can_id, data: None)
        self.events: list[str] = []
        self.frames_in = 0
        self.frames_out = 0
        self._lock = threading.RLock()
        self._tau = np.zeros(self.dof)
        self._t = clock()
        self._last_tick = self._t
        self._transforms = Transforms.for_arm(model, 4096)
        self.pucks = {i: EmulatedPuck(self, i, vers) for i in range(1, self.dof + 1)}
        self.safety = EmulatedSafetyModule(self, safety_vers, heartbeat_timeout)
        self.nodes: dict[int, EmulatedNode] = {**self.pucks, SAFETY_ID: self.safety}

    # -- the bus ---------------------------------------------------------------------------------------
    def on_frame(self, can_id: int, data: bytes) -> None:
        """A frame from the host (or anyone else on the bus)."""
        with self._lock:
            now = self._advance()
            self.frames_in += 1
            sender, target, group = decode_id(can_id)
            for node in self.nodes.values():
                if node.node_id != sender and node.accepts(target, group):
                    for out in node.handle(now, can_id, data):
                        self._send_from(node, now, out)

    def emit(self, node: EmulatedNode, can_id: int, data: bytes) -> None:
        """A frame a node sends on its own initiative (e.g. the safety module's mode broadcast)."""
        with self._lock:
            self._send_from(node, self._t, (can_id, data))

    def _send_from(self, source: EmulatedNode, now: float, frame: Frame) -> None:
        can_id, data = frame
        self.frames_out += 1
        self.send(can_id, data)
        _, target, group = decode_id(can_id)
        for node in self.nodes.values():  # the other nodes on the bus hear it too
            if node is not source and node.accepts(target, group):
                for out in node.overhear(now, can_id, data):
                    self._send_from(node, now, out)

    # -- time --------------------------------------------------------------------------------------------
    def _advance(self) -> float:
        now = self.clock()
        dt = now - self._t
        if dt > 0:
            self.plant.step(min(dt, 0.05))  # a stalled clock thread must not make the plant jump
            self._t = now
        return now

    def tick(self) -> None:
        """Advance the plant to now and run the safety module's time-driven checks. A tick that comes much
        later than the last one means this process was starved: the host is not to blame for the replies
        the emulator did not send meanwhile, so the heartbeat restarts (time stood still for the arm too:
        the plant steps at most 50 ms)."""
        with self._lock:
            now = self._advance()
            if now - self._last_tick > self.safety.heartbeat_timeout / 2:
                self.safety.emulator_starved(now)
            self._last_tick = now
            self.safety.tick(now)

    # -- what the nodes use -------------------------------------------------------------------------
    def motor_angle(self, index: int) -> float:
        return float(self.plant.motor_angles()[index])

    def set_motor_torque(self, index: int, nm: float) -> None:
        self._tau[index] = nm
        self.plant.set_motor_torques(self._tau)

    def set_braking(self, index: int, on: bool) -> None:
        self.plant.set_braking(index, on)

    def counts_to_joint(self, counts: np.ndarray) -> np.ndarray:
        return self._transforms.counts_to_joint(counts)

    def power_pucks(self, on: bool) -> None:
        for p in self.pucks.values():
            p.power_on() if on else p.power_off()

    def log_event(self, text: str) -> None:
        self.events.append(text)
        log.info("%s", text)

    # -- pendant and fault injection --------------------------------------------------------------------
    def pendant(self, action: str) -> None:
        """``idle``, ``activate``, ``estop`` or ``release``, as an operator on the pendant; and ``home``: the
        operator pushes the unpowered arm back to its home pose by hand (libbarrett's E-stop recovery)."""
        actions = {
            "idle": self.safety.press_idle,
            "activate": self.safety.press_activate,
            "estop": self.safety.estop,
            "release": self.safety.release_estop,
            "home": self._put_home,
        }
        if action not in actions:
            raise ValueError(f"unknown pendant action {action!r} (choose from {', '.join(actions)})")
        with self._lock:
            self._advance()
            actions[action]()

    def _put_home(self) -> None:
        if self.mode == SafetyMode.ACTIVE:
            raise ValueError("the arm is active: press Shift+Idle (or E-stop) before moving it by hand")
        self.plant.set_joint_positions(arm_params(self.model).home[: self.dof])

    def set_bus_voltage(self, volts: int) -> None:
        with self._lock:
            self.safety.values["VBUS"] = volts
            for p in self.pucks.values():
                p.values["VBUS"] = volts

    @property
    def mode(self) -> SafetyMode:
        return self.safety.mode

    def pendant_state(self) -> PendantState:
        with self._lock:
            return self.safety.pendant()

    def joint_positions(self) -> np.ndarray:
        return self.plant.joint_positions()
