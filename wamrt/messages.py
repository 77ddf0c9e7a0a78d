"""Message schemas: one tagged msgspec Struct per message type, and the registry of all of them.

On the wire a message is JSON (so any zenoh subscriber can read it) and its zenoh encoding names type
and version: ``application/json;wamrt.NodeState/1``. Fields added later always get defaults, so old
readers and old writers keep working (msgspec ignores unknown fields and fills in defaults).
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal

import msgspec

MIME = "application/json"
_REGISTRY: dict[str, type[Message]] = {}


class Message(msgspec.Struct, tag=True, tag_field="type", kw_only=True):
    """Base of every wamrt message. Subclasses register themselves under ``wamrt.<ClassName>``."""

    VERSION: ClassVar[int] = 1

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = type_name(cls)
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            other = _REGISTRY[name].__module__
            raise TypeError(f"message type {name} defined twice ({other}, {cls.__module__})")
        _REGISTRY[name] = cls


def type_name(cls: type[Message]) -> str:
    return f"wamrt.{cls.__name__}"


def encoding_of(cls: type[Message]) -> str:
    """The zenoh encoding string of a message type, e.g. ``application/json;wamrt.NodeState/1``."""
    return f"{MIME};{type_name(cls)}/{cls.VERSION}"


def parse_encoding(encoding: str) -> tuple[str, int] | None:
    """``(type name, version)`` from a wamrt encoding string, or ``None`` if it is not one."""
    mime, _, schema = encoding.partition(";")
    if mime != MIME or not schema.startswith("wamrt."):
        return None
    name, _, version = schema.rpartition("/")
    if not name or not version.isdigit():
        return None
    return name, int(version)


def message_type(name: str) -> type[Message] | None:
    """The registered message class called *name* (``wamrt.NodeState``), or ``None``."""
    return _REGISTRY.get(name)


def registered() -> dict[str, type[Message]]:
    return dict(_REGISTRY)


# -- runtime messages ------------------------------------------------------------------------------

NodePhase = Literal["starting", "running", "restarting", "failed", "finished", "stopping", "stopped"]


class NodeState(Message):
    """A node's application heartbeat, published by the runtime on ``wamrt/{rig}/alive/{node}/state``.

    ``beats`` counts the node's own progress reports; when it stops rising for ``stall_timeout_s`` the
    node is ``stalled`` and the daemon stops petting the systemd watchdog.
    """

    node: str
    kind: str
    backend: str | None = None
    phase: NodePhase = "starting"
    seq: int = 0
    beats: int = 0
    beat_age_s: float = 0.0
    stalled: bool = False
    restarts: int = 0
    last_error: str | None = None
    host: str = ""
    pid: int = 0
    uptime_s: float = 0.0
    stamp: float = 0.0  # wall-clock seconds (time.time()) when published
    status: str = ""  # the node's own one-line status (the wam node: its control rate, real-time scheduling)


class SubscriptionStats(Message):
    """Counters of one subscription of a process's bus."""

    key: str
    received: int = 0
    dropped: int = 0
    undecodable: int = 0
    rejected: int = 0  # put on another key expression than this concrete key (a wildcard): dropped


class QueryableStats(Message):
    """Counters of one queryable of a process's bus."""

    key: str
    served: int = 0
    failed: int = 0  # the handler raised: an error reply said why
    # an undecodable request (an error reply named the key), the queue was full, or (on a concrete key) a
    # query on another key expression, e.g. a wildcard (an error reply said so)
    rejected: int = 0


class SystemStatus(Message):
    """What one wamrt process is running, published on ``wamrt/{rig}/system/status``."""

    rig: str
    host: str
    pid: int
    version: str
    uptime_s: float = 0.0
    nodes: list[NodeState] = []
    published: int = 0
    subscriptions: list[SubscriptionStats] = []
    queryables: list[QueryableStats] = []
    stamp: float = 0.0


class Ping(Message):
    """A diagnostic message: round-trip probes (``wamrt bench bus``) and connectivity tests."""

    seq: int
    t_ns: int = 0
    pad: str = ""


# -- arm messages ----------------------------------------------------------------------------------

SafetyModeName = Literal["ESTOP", "IDLE", "ACTIVE"]
PendantAction = Literal["idle", "activate", "estop", "release", "home"]  # home: the emulator's arm, by hand


class SafetyStatus(Message):
    """The safety module of an arm, on ``wamrt/{rig}/arm/{arm}/safety`` (on change and at 1 Hz).

    ``levels`` are the PEN status fields (velocity, torque, voltage, heartbeat, other): SAFE, WARNING or
    FAULT; ``faults`` lists the latched ones; ``display`` is the pendant's 7-segment character.
    """

    arm: str
    mode: SafetyModeName
    source: str = "emulator"  # "emulator" (the emulated module itself) or "driver" (the driver's view)
    levels: dict[str, str] = {}
    faults: list[str] = []
    last_error: str | None = None
    display: str = ""
    estop_latched: bool = False
    zeroed: bool = False
    bus_voltage: float = 0.0
    speed: float = 0.0
    seq: int = 0
    stamp: float = 0.0


class CanBusLoad(Message):
    """Load of an emulated arm's CAN bus against its bit rate, on ``wamrt/{rig}/arm/{arm}/bus`` (1 Hz)."""

    arm: str
    bitrate: int
    frames: int = 0
    frames_per_s: float = 0.0
    bits_per_s: float = 0.0
    utilisation: float = 0.0
    delayed: int = 0  # frames held back because the bus was busy
    dropped: int = 0
    max_delay_s: float = 0.0
    stamp: float = 0.0


class BottleState(Message):
    """The scene's bottles, on ``wamrt/{rig}/scene/bottles`` (1 Hz, from the MuJoCo plant): B of eq. 5."""

    knocked: list[str] = []
    count: int = 0  # B: bottles tilted past 45° or moved off their spot
    positions: dict[str, list[float]] = {}
    scene: str = ""  # which part of the scene: "" all of it, "arm2" that arm's part (one emulator per arm)
    stamp: float = 0.0


class DirectionalPoint(Message):
    """A Cartesian target for the tool, robot frame (x towards the table centre, z up from the mounting
    plate), metres, on ``wamrt/{rig}/arm/{arm}/target`` at 10 Hz (docs/design.md §3).

    The driver follows one ``source`` at a time (the first after Shift+Activate, until the arm leaves ACTIVE
    or a ``hold`` command), each point stamped (``time.time()``) after the activation edge, ``seq`` rising:
    others are rejected and counted (``ArmState.targets_rejected``; wamrt/drivers/wam/targets.py)."""

    x: float
    y: float
    z: float
    seq: int = 0
    stamp: float = 0.0
    source: str = ""  # the publisher: a name and a token of its process (one stream per publisher)


class ArmState(Message):
    """The WAM driver's state of an arm, on ``wamrt/{rig}/arm/{arm}/state`` (decimated from 500 Hz)."""

    arm: str
    # starting, waiting (for Shift-activate), running, faulted, refused (the host cannot hold even a 4 ms
    # period: activation is undone), reconnecting (CAN link lost)
    phase: str = "starting"
    safety: SafetyModeName = "IDLE"
    mode: str = "hold"  # controller mode: hold, follow, move
    q: list[float] = []
    qd: list[float] = []
    tau: list[float] = []
    tool: list[float] = []  # tool plate, robot frame
    stale_target: bool = False
    fault: str | None = None
    fault_at: float | None = None  # wall-clock time the loop faulted (time.time())
    message: str = ""
    loop: dict[str, float] = {}
    seq: int = 0
    stamp: float = 0.0
    period_s: float = 0.002  # the control period the loop runs at (its governor may lengthen it: 2 … 4 ms)
    reply_window_s: float = 0.0  # how long a cycle waits for the pucks' replies (follows their latency)
    timing: str = ""  # why it runs at that period, with the measured figures
    refused: str | None = None  # why the arm must not be activated (Shift+Activate is undone), if it must not
    realtime: str = ""  # the loop's scheduling and memory: "SCHED_FIFO 80, memory locked", or what was refused
    target_owner: str | None = None  # the source of the directional points the arm follows (one at a time)
    targets_rejected: int = 0  # directional points refused (arm not active, stamped before activation, ...)
    target_rejection: str = ""  # why the last one was refused


class ArmCommand(Message):
    """A command to the WAM driver (queryable ``wamrt/{rig}/arm/{arm}/command``); the reply is an ArmState."""

    action: Literal["hold", "move", "home", "recover"]
    q: list[float] = []  # for move: the joint pose


class PendantCommand(Message):
    """An operator's pendant action, sent to the emulator's ``wamrt/{rig}/arm/{arm}/pendant`` queryable."""

    action: PendantAction


# -- skeleton messages -----------------------------------------------------------------------------

JointName = Literal[
    "head",
    "neck",
    "torso",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_hand",
    "right_hand",
    "left_hip",
    "right_hip",
]
GestureName = Literal["right_hand_raised", "right_hand_lowered"]


class SkeletonJoint(msgspec.Struct, kw_only=True):
    """One tracked joint: position in metres in the camera frame, and the tracker's confidence 0…1."""

    x: float
    y: float
    z: float
    confidence: float = 1.0


class SkeletonFrame(Message):
    """The user's skeleton, on ``wamrt/{rig}/skeleton/frame`` at the source rate (30 Hz).

    Camera frame as OpenNI's world coordinates, in metres: x to the camera's right as seen from behind it
    (mirror off), y up, z away from the camera along the optical axis. ``joints`` holds what the source
    knows (both hands at least); a joint the tracker lost is absent or has confidence 0.
    """

    source: str  # e.g. "synthetic", "oni:kinect_3dj_test.oni", "jsonl:session.jsonl"
    frame: int
    stamp: float  # seconds, the source's clock (time.time() for live sources, the recording's for files)
    joints: dict[str, SkeletonJoint] = {}
    user: int = 1
    right_hand_raised: bool = False  # the raised-right-hand posture is being held now


class GestureEvent(Message):
    """A gesture, on ``wamrt/{rig}/skeleton/gesture`` when it happens."""

    source: str
    gesture: GestureName
    frame: int
    stamp: float
    user: int = 1


# -- intervention and trajectories -------------------------------------------------------------------

InterventionPhase = Literal["idle", "approach", "execute", "posture", "follow", "connect", "done"]
TaskName = Literal["single", "dual"]  # the paper's two tasks (wamrt.task), named here for messages and options
TrajectorySource = Literal["user", "synthetic", "learned", "al_rollout", "nominal"]


class InterventionState(Message):
    """The intervention FSM, on ``wamrt/{rig}/intervention/state`` (on change and at 10 Hz)."""

    phase: InterventionPhase
    task: str = "single"
    index: int = -1  # last point executed
    points: int = 0  # length of the trajectory being played
    cut: int | None = None  # I_cut
    connect: int | None = None  # I_con
    holding: bool = False  # FOLLOW holds: hands lost or low confidence
    hold_reason: str = ""
    trajectory: str | None = None  # id of the trajectory being played
    sample: str | None = None  # id of the stored sample, once written
    unsaved: int = 0  # records kept in memory because their write failed (a full disk): retried
    store_error: str = ""  # why the last write failed
    seq: int = 0
    stamp: float = 0.0


class InterventionCommand(Message):
    """A command to the intervention node (queryable ``wamrt/{rig}/intervention/command``)."""

    action: Literal["start", "pause", "resume", "abort"]
    trajectory: str | None = None  # start: a stored trajectory's id; default: the nominal straight line


class TrajectoryArm(msgspec.Struct, kw_only=True):
    """One arm's part of a trajectory record: robot-frame (x, y, z) points at 10 Hz."""

    points: list[list[float]]
    original: list[list[float]] = []  # for samples: the trajectory the robot was playing
    cut: int | None = None
    connect: int | None = None


RewardSource = Literal["measured", "geometric"]


class SampleWeight(msgspec.Struct, kw_only=True):
    """One sample's part in a learned trajectory (HGL, and HGAL's start): the eq. 5 reward its REPS weight came
    from, where that reward came from, and the weight.

    ``measured``: the reward the intervention node stored (the tool path the arm took, the bottles the scene
    saw knocked over); ``geometric``: eq. 5 of the sample's commanded points (no emulator measured the run)."""

    id: str
    reward: float  # the reward HGL weighted the sample by
    reward_source: RewardSource
    weight: float  # the sample's REPS weight p_k (eq. 3)
    geometric_reward: float | None = None  # eq. 5 of its points, for comparison


class TrajectoryRecord(Message):
    """A stored trajectory: a user's corrected sample, or a learned result (``wamrt/{rig}/trajectories/**``).

    The same Struct is the file on disk (``<state>/trajectories/<id>.json``) and the zenoh payload."""

    id: str
    kind: Literal["sample", "run", "learned"]  # sample: a run with an intervention; run: played untouched
    source: TrajectorySource
    task: str = "single"
    created: float = 0.0  # time.time()
    arms: dict[str, TrajectoryArm] = {}
    reward: float | None = None
    path_length: float | None = None
    knocked: list[str] | None = None  # bottles knocked, as the emulator measured them (None: not measured)
    method: str | None = None  # for learned trajectories: HGL, AL, HGAL
    parents: list[str] = []  # the samples a learned trajectory came from
    note: str = ""
    sample_weights: list[SampleWeight] = []  # learned by HGL or HGAL: how each parent was weighted


class TrajectorySummary(msgspec.Struct, kw_only=True):
    id: str
    kind: str
    source: str
    task: str
    created: float
    reward: float | None = None
    knocked: int | None = None
    method: str | None = None


class TrajectoryList(Message):
    """The store's answer to ``wamrt/{rig}/trajectories/list``."""

    items: list[TrajectorySummary] = []


# -- learner ---------------------------------------------------------------------------------------

LearnMethod = Literal["HGL", "AL", "HGAL"]


class LearnRequest(Message):
    """A learn request to ``wamrt/{rig}/learner/learn`` (any worker) or ``…/learner/<worker>/learn``; the reply
    is the learned :class:`TrajectoryRecord`, also stored."""

    method: LearnMethod = "HGL"
    task: TaskName = "single"
    samples: list[str] = []  # sample ids; empty: every stored sample of the task
    rollouts: int = 20  # AL/HGAL: rollouts per update
    updates: int = 100  # AL/HGAL: REPS updates
    epsilon: float = 0.5  # HGL's REPS KL bound
    seed: int = 0
    id: str = ""  # the requester's id for progress messages (default: assigned)


LearnState = Literal["queued", "running", "done", "failed"]


class LearnProgress(Message):
    """Progress of learn requests, on ``wamrt/{rig}/learner/progress``."""

    id: str
    worker: str
    state: LearnState
    method: str = ""
    detail: str = ""
    elapsed_s: float = 0.0
    result: str | None = None  # the learned trajectory's id
    stamp: float = 0.0
    sample_weights: list[SampleWeight] = []  # done (HGL, HGAL): how each sample was weighted, as in the result
