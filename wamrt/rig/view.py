"""What ``wamrt view`` shows in Foxglove, as pure functions: rig messages in, views out (docs/view.md).

Nothing here opens a session or a server. :class:`Viewer` takes the messages ``wamrt view`` receives
(:meth:`Viewer.on_message`) and answers with the JSON views to publish at once (msgspec Structs, one topic
each), and on demand the frame transforms and the 3D scene (:meth:`Viewer.transforms`, :meth:`Viewer.entities`);
:func:`to_frame_transforms` and :func:`to_scene_update` turn those into the foxglove-sdk messages (the one place
that imports ``foxglove``, lazily: the rest works without the ``view`` extra).

Frames: ``world`` is the emulated scene's (arm 1's robot frame: the tabletop at z = 0, x towards the table
centre); ``{arm}/base`` an arm's robot frame (its mounting plate, where the emulator puts it), ``{arm}/shoulder``
libbarrett's base frame (SHOULDER_HEIGHT above), ``{arm}/link1..n`` its DH frames and ``{arm}/tool`` the tool
plate; ``camera`` the skeleton's (OpenNI's, turned so that a hand's motion and the tool motion it commands
point the same way, at :data:`CAMERA_POSITION`, a display placement: the real camera's is not measured).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import msgspec
import numpy as np
from numpy.typing import ArrayLike, NDArray

from wamrt.arm import kinematics
from wamrt.arm.models import MODELS, Model, dof
from wamrt.arm.params import SHOULDER_HEIGHT, arm_params
from wamrt.backends.emulator.mujoco_model import (
    BOTTLE_HEIGHT,
    BOTTLE_RADIUS,
    TABLE_SIZE,
    ArmPlacement,
    dual_arm_scene,
    single_arm_scene,
)
from wamrt.messages import ArmState, BottleState, DirectionalPoint, InterventionState, Message, SkeletonFrame
from wamrt.task import CAMERA_TO_ROBOT

if TYPE_CHECKING:
    import foxglove.messages as fm

Array = NDArray[np.float64]

WORLD = "world"
CAMERA = "camera"
CAMERA_POSITION = (TABLE_SIZE + 2.2, 0.0, 1.4)  # where the skeleton is drawn (world): beyond the table, 1.4 m up
PATH_SPACING_M = 0.002  # a tool point is added to the path when it moved this far from the last one
PATH_MAX_POINTS = 5000  # the oldest points go first beyond this
HANDS = ("left_hand", "right_hand")


# -- the JSON views (their JSON Schemas name the Foxglove channels' schemas) ---------------------------------
class Vec3(msgspec.Struct, kw_only=True):
    x: float
    y: float
    z: float


class Quat(msgspec.Struct, kw_only=True):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0


class Joints(msgspec.Struct, kw_only=True):
    """An arm's joint angles [rad], velocities [rad/s] and torques [N·m], with its phase and modes."""

    arm: str
    model: str | None  # the config's, or guessed from the number of joints; None: unknown
    stamp: float
    seq: int
    phase: str
    safety: str
    mode: str
    names: list[str]
    q: list[float]
    qd: list[float]
    tau: list[float]


class ToolPose(msgspec.Struct, kw_only=True):
    """The tool plate: position and orientation in the arm's robot frame, and its position in the world."""

    arm: str
    stamp: float
    frame_id: str
    position: Vec3
    orientation: Quat | None  # None: the arm's model is unknown (the position is the driver's)
    world: Vec3


class Target(msgspec.Struct, kw_only=True):
    """The last directional point commanded to an arm, robot frame and world."""

    arm: str
    stamp: float
    seq: int
    source: str
    position: Vec3
    world: Vec3


class Path(msgspec.Struct, kw_only=True):
    """A path so far (since the run began), in the world frame."""

    arm: str
    kind: Literal["tool", "commanded"]
    frame_id: str
    points: list[Vec3]
    length_m: float


class Point(msgspec.Struct, kw_only=True):
    x: float
    y: float
    z: float
    confidence: float


class Skeleton(msgspec.Struct, kw_only=True):
    """The user's skeleton in the camera frame (OpenNI's), its hands apart; None: not tracked."""

    source: str
    frame: int
    stamp: float
    user: int
    right_hand_raised: bool
    frame_id: str
    left_hand: Point | None
    right_hand: Point | None
    joints: dict[str, Point]


class BottleView(msgspec.Struct, kw_only=True):
    name: str
    standing: bool
    position: Vec3  # world; the body centre
    measured: bool  # False: the emulator did not say where it is, this is its spot in the task


class Bottles(msgspec.Struct, kw_only=True):
    """The scene's bottles, all parts of the scene together (one emulator per arm publishes its own part)."""

    stamp: float
    count: int
    knocked: list[str]
    bottles: list[BottleView]


class Transform(msgspec.Struct, kw_only=True):
    """A frame's pose in its parent frame (foxglove.FrameTransform without its time)."""

    parent: str
    child: str
    translation: Vec3
    rotation: Quat


class Color(msgspec.Struct, kw_only=True):
    r: float
    g: float
    b: float
    a: float = 1.0


class Shape(msgspec.Struct, kw_only=True):
    """One primitive of a scene entity, axis-aligned: a cube, an upright cylinder, a sphere, a line strip (its
    ``points``) or a billboard text at ``position``."""

    kind: Literal["cube", "cylinder", "sphere", "line", "text"]
    color: Color
    position: Vec3 = msgspec.field(default_factory=lambda: Vec3(x=0.0, y=0.0, z=0.0))
    size: Vec3 = msgspec.field(default_factory=lambda: Vec3(x=0.0, y=0.0, z=0.0))
    points: list[Vec3] = []
    thickness: float = 0.0  # line: metres
    text: str = ""
    font_size: float = 0.0  # text: metres


class Entity(msgspec.Struct, kw_only=True):
    id: str
    frame_id: str = WORLD
    shapes: list[Shape] = []


STANDING = Color(r=0.2, g=0.7, b=0.3, a=0.9)  # the emulator's bottle colour
KNOCKED = Color(r=0.85, g=0.15, b=0.1, a=0.9)
TABLE = Color(r=0.55, g=0.42, b=0.3, a=1.0)  # the emulator's table colour
TOOL_PATH = Color(r=1.0, g=0.55, b=0.0)
COMMANDED = Color(r=0.2, g=0.45, b=1.0)
ARM = Color(r=0.75, g=0.75, b=0.8)
JOINT = Color(r=0.9, g=0.9, b=0.9, a=0.8)
HAND = {"left_hand": Color(r=0.2, g=0.6, b=1.0), "right_hand": Color(r=1.0, g=0.3, b=0.5)}
RAISED = Color(r=1.0, g=0.85, b=0.1)
TEXT = Color(r=1.0, g=1.0, b=1.0)


def json_schema(cls: type[msgspec.Struct], title: str) -> dict[str, Any]:
    """*cls*'s JSON Schema as a Foxglove channel takes it: an object, titled *title* (the schema's name)."""
    (_,), defs = msgspec.json.schema_components([cls], ref_template="#/$defs/{name}")
    top = dict(defs.pop(cls.__name__))
    top.pop("title", None)
    return {"title": title, **top, **({"$defs": defs} if defs else {})}


def vec(p: ArrayLike) -> Vec3:
    x, y, z = (float(v) for v in np.asarray(p, dtype=float)[:3])
    return Vec3(x=x, y=y, z=z)


def quat(r: ArrayLike) -> Quat:
    """The unit quaternion (x, y, z, w; w ≥ 0) of a 3×3 rotation matrix."""
    m = np.asarray(r, dtype=float)[:3, :3]
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    sign = -1.0 if w < 0 else 1.0
    return Quat(x=sign * x / n, y=sign * y / n, z=sign * z / n, w=sign * w / n)


def _yaw_matrix(yaw: float) -> Array:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# -- arms -------------------------------------------------------------------------------------------------
_PLACES = {p.name: p for p in dual_arm_scene().arms}  # arm1 stands where the single-arm scene has it too


def placement(arm: str) -> ArmPlacement:
    """Where the emulated scene puts *arm* (an arm it does not know: at the world's origin)."""
    return _PLACES.get(arm, ArmPlacement(arm))


def robot_to_world(place: ArmPlacement, p: ArrayLike) -> Array:
    """A point in *place*'s robot frame, in the world."""
    return _yaw_matrix(place.yaw) @ np.asarray(p, dtype=float)[:3] + np.asarray(place.pos, dtype=float)


def arm_model(msg: ArmState, configured: Mapping[str, Model] | None = None) -> Model | None:
    """The arm's model: the config's, else wam4 for 4 joints and wam7w for 7; None when neither says."""
    if configured and msg.arm in configured:
        return configured[msg.arm]
    return {4: "wam4", 7: "wam7w"}.get(len(msg.q))  # type: ignore[return-value]


def _fk_ready(msg: ArmState, model: Model | None) -> bool:
    return model in MODELS and model is not None and len(msg.q) == dof(model)


def link_poses(q: ArrayLike, model: Model) -> Array:
    """Poses ``(n + 1, 4, 4)`` in the arm's robot frame of DH frames 1..n and the tool plate
    (:func:`wamrt.arm.kinematics.joint_frames` and :func:`~wamrt.arm.kinematics.fk`, raised to the plate)."""
    up = np.eye(4)
    up[2, 3] = SHOULDER_HEIGHT
    poses = np.concatenate([kinematics.joint_frames(q, model), kinematics.fk(q, model)[None]])
    return up @ poses


def joints_view(msg: ArmState, model: Model | None) -> Joints:
    return Joints(
        arm=msg.arm,
        model=model,
        stamp=msg.stamp,
        seq=msg.seq,
        phase=msg.phase,
        safety=msg.safety,
        mode=msg.mode,
        names=[f"j{i + 1}" for i in range(len(msg.q))],
        q=list(msg.q),
        qd=list(msg.qd),
        tau=list(msg.tau),
    )


def tool_pose(msg: ArmState, model: Model | None) -> ToolPose | None:
    """The tool plate: the driver's position (``ArmState.tool``), the orientation from the forward kinematics;
    both from the kinematics when the driver gave no position; None when there is neither."""
    place = placement(msg.arm)
    tip = link_poses(msg.q, model)[-1] if model is not None and _fk_ready(msg, model) else None
    if len(msg.tool) == 3:
        position = np.asarray(msg.tool, dtype=float)
    elif tip is not None:
        position = tip[:3, 3]
    else:
        return None
    return ToolPose(
        arm=msg.arm,
        stamp=msg.stamp,
        frame_id=f"{msg.arm}/base",
        position=vec(position),
        orientation=None if tip is None else quat(tip),
        world=vec(robot_to_world(place, position)),
    )


def arm_transforms(msg: ArmState, model: Model | None) -> list[Transform]:
    """``world → {arm}/base → {arm}/shoulder → {arm}/link1 → … → {arm}/link{n} → {arm}/tool``: the mounting
    plate, libbarrett's base frame, the DH frames (each in the one before) and the tool plate; the base frames
    alone when the joint angles do not fit the model."""
    arm, place = msg.arm, placement(msg.arm)
    out = [
        Transform(
            parent=WORLD,
            child=f"{arm}/base",
            translation=vec(place.pos),
            rotation=quat(_yaw_matrix(place.yaw)),
        ),
        Transform(
            parent=f"{arm}/base",
            child=f"{arm}/shoulder",
            translation=Vec3(x=0.0, y=0.0, z=SHOULDER_HEIGHT),
            rotation=Quat(),
        ),
    ]
    if model is None or not _fk_ready(msg, model):
        return out
    par = arm_params(model)
    links = kinematics.link_transform(np.asarray(msg.q, dtype=float), par.dh[:, 0], par.dh[:, 1], par.dh[:, 2])
    parent = f"{arm}/shoulder"
    for i, t in enumerate(links, start=1):
        out.append(Transform(parent=parent, child=f"{arm}/link{i}", translation=vec(t[:3, 3]), rotation=quat(t)))
        parent = f"{arm}/link{i}"
    out.append(
        Transform(
            parent=parent, child=f"{arm}/tool", translation=Vec3(x=0.0, y=0.0, z=par.tool_offset), rotation=Quat()
        )
    )
    return out


def arm_points(msg: ArmState, model: Model | None) -> list[Vec3]:
    """The arm as a stick figure in the world: mounting plate, shoulder, the DH frames' origins, tool plate."""
    place = placement(msg.arm)
    pts = [np.zeros(3), np.array([0.0, 0.0, SHOULDER_HEIGHT])]
    if model is not None and _fk_ready(msg, model):
        pts += list(link_poses(msg.q, model)[:, :3, 3])
    return [vec(robot_to_world(place, p)) for p in pts]


def target_view(arm: str, msg: DirectionalPoint) -> Target:
    p = (msg.x, msg.y, msg.z)
    return Target(
        arm=arm,
        stamp=msg.stamp,
        seq=msg.seq,
        source=msg.source,
        position=vec(p),
        world=vec(robot_to_world(placement(arm), p)),
    )


class PathTrace:
    """A path so far: points (world) at least *spacing* m apart, at most *max_points* (the oldest dropped)."""

    def __init__(self, spacing: float = PATH_SPACING_M, max_points: int = PATH_MAX_POINTS) -> None:
        self.spacing, self.max_points = spacing, max_points
        self.points: list[Array] = []
        self.length = 0.0

    def add(self, p: ArrayLike) -> bool:
        """Add *p* if it moved far enough; whether it was added."""
        p = np.asarray(p, dtype=float)[:3]
        if self.points:
            step = float(np.linalg.norm(p - self.points[-1]))
            if step < self.spacing:
                return False
            self.length += step
        self.points.append(p)
        if len(self.points) > self.max_points:
            del self.points[0]
        return True

    def clear(self) -> None:
        self.points, self.length = [], 0.0

    def view(self, arm: str, kind: Literal["tool", "commanded"]) -> Path:
        return Path(arm=arm, kind=kind, frame_id=WORLD, points=[vec(p) for p in self.points], length_m=self.length)


# -- the user -----------------------------------------------------------------------------------------------
def camera_to_world(p: ArrayLike) -> Array:
    """A camera-frame point where the scene draws it (:data:`CAMERA_POSITION`, axes by ``CAMERA_TO_ROBOT``)."""
    return CAMERA_TO_ROBOT @ np.asarray(p, dtype=float)[:3] + np.asarray(CAMERA_POSITION)


def camera_transform() -> Transform:
    return Transform(parent=WORLD, child=CAMERA, translation=vec(CAMERA_POSITION), rotation=quat(CAMERA_TO_ROBOT))


def skeleton_view(msg: SkeletonFrame) -> Skeleton:
    joints = {n: Point(x=j.x, y=j.y, z=j.z, confidence=j.confidence) for n, j in msg.joints.items()}

    def hand(name: str) -> Point | None:
        j = joints.get(name)
        return j if j is not None and j.confidence > 0 else None

    return Skeleton(
        source=msg.source,
        frame=msg.frame,
        stamp=msg.stamp,
        user=msg.user,
        right_hand_raised=msg.right_hand_raised,
        frame_id=CAMERA,
        left_hand=hand("left_hand"),
        right_hand=hand("right_hand"),
        joints=joints,
    )


# -- the scene ----------------------------------------------------------------------------------------------
def nominal_bottles(task: str) -> dict[str, Array]:
    """The bottles' spots (world, body centres) in the emulated scene of *task* (``single`` / ``dual``)."""
    scene = dual_arm_scene() if task == "dual" else single_arm_scene()
    return {b.name: np.array([b.xy[0], b.xy[1], b.height / 2]) for b in scene.bottles}


def bottles_view(parts: Mapping[str, BottleState], task: str = "single") -> Bottles:
    """The bottles of every part of the scene (``BottleState.scene``); a bottle the emulator gave no position
    of is drawn on its spot of *task*'s scene."""
    spots = nominal_bottles(task)
    knocked: set[str] = set()
    positions: dict[str, list[float]] = {}
    stamp = 0.0
    for part in parts.values():
        knocked |= set(part.knocked)
        positions |= part.positions
        stamp = max(stamp, part.stamp)
    names = sorted(set(spots) | set(positions) | knocked)
    bottles = [
        BottleView(
            name=n,
            standing=n not in knocked,
            position=vec(positions[n] if n in positions and len(positions[n]) >= 3 else spots.get(n, np.zeros(3))),
            measured=n in positions,
        )
        for n in names
    ]
    return Bottles(stamp=stamp, count=len(knocked), knocked=sorted(knocked), bottles=bottles)


def table_entity() -> Entity:
    half = TABLE_SIZE / 2
    return Entity(
        id="table",
        shapes=[
            Shape(
                kind="cube",
                color=TABLE,
                position=Vec3(x=half, y=0.0, z=-0.02),
                size=Vec3(x=TABLE_SIZE, y=TABLE_SIZE, z=0.04),
            )
        ],
    )


def bottle_entities(b: Bottles) -> list[Entity]:
    """Upright cylinders, green standing, red knocked (a knocked one where its centre is, not lying down:
    ``BottleState`` gives positions only)."""
    size = Vec3(x=2 * BOTTLE_RADIUS, y=2 * BOTTLE_RADIUS, z=BOTTLE_HEIGHT)
    return [
        Entity(
            id=f"bottle/{x.name}",
            shapes=[Shape(kind="cylinder", color=STANDING if x.standing else KNOCKED, position=x.position, size=size)],
        )
        for x in b.bottles
    ]


def path_entity(p: Path) -> Entity:
    color, thickness = (TOOL_PATH, 0.008) if p.kind == "tool" else (COMMANDED, 0.004)
    line = [Shape(kind="line", color=color, points=p.points, thickness=thickness)] if len(p.points) >= 2 else []
    return Entity(id=f"{p.arm}/{p.kind}_path", shapes=line)


def target_entity(t: Target) -> Entity:
    d = 0.03
    return Entity(
        id=f"{t.arm}/target", shapes=[Shape(kind="sphere", color=COMMANDED, position=t.world, size=Vec3(x=d, y=d, z=d))]
    )


def arm_entity(arm: str, points: Sequence[Vec3]) -> Entity:
    d = 0.05
    joints = [Shape(kind="sphere", color=JOINT, position=p, size=Vec3(x=d, y=d, z=d)) for p in points[1:]]
    return Entity(
        id=f"{arm}/links", shapes=[Shape(kind="line", color=ARM, points=list(points), thickness=0.03), *joints]
    )


def skeleton_entity(s: Skeleton) -> Entity:
    """The tracked joints as spheres where the scene puts the camera; the hands larger (the right one yellow
    while it is raised)."""
    shapes = []
    for name, j in sorted(s.joints.items()):
        if j.confidence <= 0:
            continue
        d = 0.08 if name in HANDS else 0.04
        color = RAISED if name == "right_hand" and s.right_hand_raised else HAND.get(name, JOINT)
        shapes.append(
            Shape(kind="sphere", color=color, position=vec(camera_to_world((j.x, j.y, j.z))), size=Vec3(x=d, y=d, z=d))
        )
    return Entity(id="skeleton", shapes=shapes)


def phase_text(s: InterventionState) -> str:
    """One line: the FSM's phase, the point it is at, why it holds."""
    text: str = s.phase
    if s.points:
        text += f"  {s.index + 1}/{s.points}"
    if s.holding or s.hold_reason:
        text += f"  (holding: {s.hold_reason or 'yes'})"
    return text


def phase_entity(s: InterventionState) -> Entity:
    return Entity(
        id="intervention",
        shapes=[
            Shape(
                kind="text",
                color=TEXT,
                position=Vec3(x=TABLE_SIZE / 2, y=0.0, z=0.9),
                text=phase_text(s),
                font_size=0.06,
            )
        ],
    )


# -- the state of the view ----------------------------------------------------------------------------------
def arm_topic(arm: str, what: str) -> str:
    return f"/{arm}/{what}"


# The JSON channels: topic (``{arm}``: one per arm) → the view published on it, and the name of its schema.
JSON_CHANNELS: dict[str, tuple[type[msgspec.Struct], str]] = {
    "/{arm}/joints": (Joints, "wamrt.view.Joints"),
    "/{arm}/tool": (ToolPose, "wamrt.view.ToolPose"),
    "/{arm}/target": (Target, "wamrt.view.Target"),
    "/{arm}/tool_path": (Path, "wamrt.view.Path"),
    "/{arm}/commanded_path": (Path, "wamrt.view.Path"),
    "/skeleton": (Skeleton, "wamrt.view.Skeleton"),
    "/bottles": (Bottles, "wamrt.view.Bottles"),
    "/intervention": (InterventionState, "wamrt.InterventionState"),
}
TF_TOPIC, SCENE_TOPIC = "/tf", "/scene"  # foxglove.FrameTransforms, foxglove.SceneUpdate (protobuf)


def channel_spec(topic: str) -> tuple[type[msgspec.Struct], str]:
    """The view type and schema name of a JSON *topic* (``/arm1/joints`` → Joints)."""
    if topic in JSON_CHANNELS:
        return JSON_CHANNELS[topic]
    parts = topic.split("/")
    if len(parts) == 3 and f"/{{arm}}/{parts[2]}" in JSON_CHANNELS:
        return JSON_CHANNELS[f"/{{arm}}/{parts[2]}"]
    raise KeyError(topic)


def arm_of(key: str) -> str | None:
    """The arm a key ``wamrt/{rig}/arm/{arm}/...`` is about."""
    parts = key.split("/")
    return parts[3] if len(parts) >= 5 and parts[2] == "arm" else None


class Viewer:
    """The latest of everything ``wamrt view`` shows. :meth:`on_message` takes one received message and
    returns the JSON views it changed, ``(topic, view)``; ``tf_dirty`` / ``scene_dirty`` say whether
    :meth:`transforms` / :meth:`entities` changed since they were last taken."""

    def __init__(self, models: Mapping[str, Model] | None = None, task: str = "single") -> None:
        self.models = dict(models or {})
        self.task = task
        self.arms: dict[str, ArmState] = {}
        self.tool_paths: dict[str, PathTrace] = {}
        self.commanded: dict[str, PathTrace] = {}
        self.targets: dict[str, Target] = {}
        self.bottle_parts: dict[str, BottleState] = {}
        self.skeleton: Skeleton | None = None
        self.intervention: InterventionState | None = None
        self.latest: dict[str, msgspec.Struct] = {}  # topic → the last view published on it
        self.tf_dirty = self.scene_dirty = True

    def _path(self, paths: dict[str, PathTrace], arm: str) -> PathTrace:
        return paths.setdefault(arm, PathTrace())

    def on_message(self, key: str, msg: Message) -> list[tuple[str, msgspec.Struct]]:
        out: list[tuple[str, msgspec.Struct]] = []
        if isinstance(msg, ArmState):
            model = arm_model(msg, self.models)
            self.arms[msg.arm] = msg
            out.append((arm_topic(msg.arm, "joints"), joints_view(msg, model)))
            pose = tool_pose(msg, model)
            if pose is not None:
                out.append((arm_topic(msg.arm, "tool"), pose))
                world = (pose.world.x, pose.world.y, pose.world.z)
                if self._path(self.tool_paths, msg.arm).add(world):
                    out.append((arm_topic(msg.arm, "tool_path"), self.tool_paths[msg.arm].view(msg.arm, "tool")))
            self.tf_dirty = self.scene_dirty = True
        elif isinstance(msg, DirectionalPoint):
            arm = arm_of(key)
            if arm is None:
                return out
            t = self.targets[arm] = target_view(arm, msg)
            out.append((arm_topic(arm, "target"), t))
            if self._path(self.commanded, arm).add((t.world.x, t.world.y, t.world.z)):
                out.append((arm_topic(arm, "commanded_path"), self.commanded[arm].view(arm, "commanded")))
            self.scene_dirty = True
        elif isinstance(msg, SkeletonFrame):
            self.skeleton = skeleton_view(msg)
            out.append(("/skeleton", self.skeleton))
            self.scene_dirty = True
        elif isinstance(msg, BottleState):
            self.bottle_parts[msg.scene] = msg
            out.append(("/bottles", bottles_view(self.bottle_parts, self.task)))
            self.scene_dirty = True
        elif isinstance(msg, InterventionState):
            before = self.intervention
            if msg.task != self.task:
                self.task = msg.task
            if msg.phase == "approach" and (before is None or before.phase != "approach"):
                for trace in (*self.tool_paths.values(), *self.commanded.values()):  # a new run: new paths
                    trace.clear()
                out += [(arm_topic(a, "tool_path"), t.view(a, "tool")) for a, t in self.tool_paths.items()]
                out += [(arm_topic(a, "commanded_path"), t.view(a, "commanded")) for a, t in self.commanded.items()]
            self.intervention = msg
            out.append(("/intervention", msg))
            self.scene_dirty = True
        self.latest.update(out)
        return out

    def transforms(self) -> list[Transform]:
        self.tf_dirty = False
        out = [camera_transform()]
        for _, msg in sorted(self.arms.items()):
            out += arm_transforms(msg, arm_model(msg, self.models))
        return out

    def entities(self) -> list[Entity]:
        self.scene_dirty = False
        out = [table_entity(), *bottle_entities(bottles_view(self.bottle_parts, self.task))]
        for arm, msg in sorted(self.arms.items()):
            out.append(arm_entity(arm, arm_points(msg, arm_model(msg, self.models))))
        for arm, trace in sorted(self.tool_paths.items()):
            out.append(path_entity(trace.view(arm, "tool")))
        for arm, trace in sorted(self.commanded.items()):
            out.append(path_entity(trace.view(arm, "commanded")))
        out += [target_entity(t) for _, t in sorted(self.targets.items())]
        if self.skeleton is not None:
            out.append(skeleton_entity(self.skeleton))
        if self.intervention is not None:
            out.append(phase_entity(self.intervention))
        return out


# -- to foxglove-sdk messages -------------------------------------------------------------------------------
def _timestamp(stamp: float) -> fm.Timestamp:
    import foxglove.messages as fm

    sec = math.floor(stamp)
    return fm.Timestamp(sec=int(sec), nsec=min(999_999_999, round((stamp - sec) * 1e9)))


def to_frame_transforms(transforms: Sequence[Transform], stamp: float) -> fm.FrameTransforms:
    """foxglove.FrameTransforms of *transforms*, all at *stamp* (Unix seconds)."""
    import foxglove.messages as fm

    ts = _timestamp(stamp)
    return fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=ts,
                parent_frame_id=t.parent,
                child_frame_id=t.child,
                translation=fm.Vector3(x=t.translation.x, y=t.translation.y, z=t.translation.z),
                rotation=fm.Quaternion(x=t.rotation.x, y=t.rotation.y, z=t.rotation.z, w=t.rotation.w),
            )
            for t in transforms
        ]
    )


def to_scene_update(entities: Sequence[Entity], stamp: float) -> fm.SceneUpdate:
    """foxglove.SceneUpdate of *entities* at *stamp* (Unix seconds); each replaces the one of its id."""
    import foxglove.messages as fm

    ts = _timestamp(stamp)

    def v3(v: Vec3) -> fm.Vector3:
        return fm.Vector3(x=v.x, y=v.y, z=v.z)

    def pose(v: Vec3) -> fm.Pose:
        return fm.Pose(position=v3(v), orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))

    def color(c: Color) -> fm.Color:
        return fm.Color(r=c.r, g=c.g, b=c.b, a=c.a)

    def entity(e: Entity) -> fm.SceneEntity:
        cubes, cylinders, spheres, lines, texts = [], [], [], [], []
        for s in e.shapes:
            if s.kind == "cube":
                cubes.append(fm.CubePrimitive(pose=pose(s.position), size=v3(s.size), color=color(s.color)))
            elif s.kind == "cylinder":
                cylinders.append(
                    fm.CylinderPrimitive(
                        pose=pose(s.position), size=v3(s.size), bottom_scale=1.0, top_scale=1.0, color=color(s.color)
                    )
                )
            elif s.kind == "sphere":
                spheres.append(fm.SpherePrimitive(pose=pose(s.position), size=v3(s.size), color=color(s.color)))
            elif s.kind == "line":
                lines.append(
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        pose=pose(Vec3(x=0.0, y=0.0, z=0.0)),
                        thickness=s.thickness,
                        points=[fm.Point3(x=p.x, y=p.y, z=p.z) for p in s.points],
                        color=color(s.color),
                    )
                )
            else:
                texts.append(
                    fm.TextPrimitive(
                        pose=pose(s.position), billboard=True, font_size=s.font_size, color=color(s.color), text=s.text
                    )
                )
        return fm.SceneEntity(
            timestamp=ts,
            frame_id=e.frame_id,
            id=e.id,
            cubes=cubes,
            cylinders=cylinders,
            spheres=spheres,
            lines=lines,
            texts=texts,
        )

    return fm.SceneUpdate(entities=[entity(e) for e in entities])
