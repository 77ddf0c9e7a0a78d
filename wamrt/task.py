"""The paper's experiment as data (docs/design.md §4): task lines, bottles, heights and the reward's constants.

Every part of wamrt that needs the scene (the MuJoCo model, the synthetic user, the intervention FSM, the
learner and the experiments) reads it from here, so the numbers are written once. Coordinates are in each
arm's robot frame: origin at the WAM base (mounting plate on the tabletop), x towards the table centre,
z up; the tool points down at ``height`` above the tabletop.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wamrt.messages import TaskName

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

TABLE_SIZE = 1.3  # m, square tabletop
BOTTLE_RADIUS = 0.035
BOTTLE_HEIGHT = 0.20
TOOL_RADIUS = 0.04  # the no-collision zone adds this around each bottle
TASK_HEIGHT = 0.15  # tool plate above the tabletop
ALPHA = 0.1  # reward per metre of tool path (eq. 5)
RATE_HZ = 10.0  # directional points per second
N_POINTS = 100  # points of the nominal trajectory (10 s)
# Algorithm 1's posture window: after the stop the user takes the wheel posture within it, and the hands'
# position p_h⁰ is stored at its end (the FSM's default, the synthetic user plans for it).
POSTURE_WINDOW_S = 2.0

# How the user's hands map to a robot's plane: the user faces the camera from across the table, so a hand
# moved towards the camera (camera −z) moves the tool away from the base (+x), and a hand moved to the user's
# own right (camera −x in OpenNI's mirror-off convention: x to the camera's right, y up, z away from it)
# moves the tool to +y. robot_displacement = CAMERA_TO_ROBOT @ camera_displacement (eq. 2 uses displacements).
CAMERA_TO_ROBOT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class ArmTask:
    """One arm's part of the task, in that arm's robot frame."""

    arm: str
    start: tuple[float, float]
    end: tuple[float, float]
    bottles: dict[str, tuple[float, float]] = field(default_factory=dict)
    camera_to_robot: np.ndarray = field(default_factory=lambda: CAMERA_TO_ROBOT.copy(), compare=False)

    def line(self, n: int = N_POINTS) -> np.ndarray:
        """The nominal straight trajectory: *n* equally spaced (x, y) points from start to end."""
        s = np.linspace(0.0, 1.0, n)[:, None]
        return (1.0 - s) * np.asarray(self.start) + s * np.asarray(self.end)

    @functools.cached_property
    def bottle_xy(self) -> np.ndarray:
        """(B, 2) bottle centres in the order the nominal line meets them (computed once, read-only)."""
        xy = np.array(list(self.bottles.values()), dtype=float).reshape(-1, 2)
        direction = np.subtract(self.end, self.start)
        ordered = xy[np.argsort((xy - np.asarray(self.start)) @ direction)]
        ordered.flags.writeable = False
        return ordered


@dataclass(frozen=True)
class Task:
    """The single- or dual-arm task; ``scale`` halves path length and bottles for the dual task (eq. 5)."""

    name: TaskName
    arms: tuple[ArmTask, ...]
    height: float = TASK_HEIGHT
    n_points: int = N_POINTS
    rate_hz: float = RATE_HZ
    alpha: float = ALPHA
    bottle_radius: float = BOTTLE_RADIUS
    tool_radius: float = TOOL_RADIUS

    @property
    def scale(self) -> float:
        return 1.0 / len(self.arms)

    @property
    def clearance(self) -> float:
        """Distance from a bottle centre below which the tool disc knocks it (bottle + tool radius)."""
        return self.bottle_radius + self.tool_radius

    def arm(self, name: str) -> ArmTask:
        for a in self.arms:
            if a.arm == name:
                return a
        raise KeyError(f"task {self.name!r} has no arm {name!r} (arms: {', '.join(a.arm for a in self.arms)})")


SINGLE = Task(
    "single",
    (ArmTask("arm1", (0.5, 0.4), (0.5, -0.4), {"C1": (0.5, 0.0), "D1": (0.5, -0.2)}),),
)
DUAL = Task(
    "dual",
    (
        ArmTask("arm1", (0.5, 0.4), (0.5, -0.4), {"C1": (0.5, 0.0), "D1": (0.5, -0.2)}),
        # Arm 2 faces arm 1 across the table: its frame is arm 1's turned 180° about z, so a hand
        # displacement that moves arm 1 by (dx, dy) moves arm 2 by (−dx, −dy) in arm 2's own frame.
        ArmTask(
            "arm2",
            (0.5, -0.4),
            (0.5, 0.4),
            {"C2": (0.5, 0.0), "D2": (0.5, 0.2)},
            camera_to_robot=np.diag([-1.0, -1.0, 1.0]) @ CAMERA_TO_ROBOT,
        ),
    ),
)
TASKS: dict[str, Task] = {"single": SINGLE, "dual": DUAL}


def task(name: str) -> Task:
    try:
        return TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r} (known: {', '.join(TASKS)})") from None


@dataclass(frozen=True)
class Workspace:
    """Box for directional points in the robot frame [m] (the experiment's geometry).

    Robot frame: origin on the WAM's mounting plate (on the tabletop), x towards the table centre, z up;
    z is the height above the tabletop.
    """

    x: tuple[float, float] = (0.25, 0.85)
    y: tuple[float, float] = (-0.6, 0.6)
    z: tuple[float, float] = (0.05, 0.5)

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"workspace {name} range {lo}..{hi} is empty")

    @property
    def lower(self) -> Array:
        return np.array([self.x[0], self.y[0], self.z[0]])

    @property
    def upper(self) -> Array:
        return np.array([self.x[1], self.y[1], self.z[1]])


TABLE_WORKSPACE = Workspace()


def clamp_to_workspace(point: ArrayLike, workspace: Workspace = TABLE_WORKSPACE) -> tuple[Array, BoolArray]:
    """Clamp robot-frame point(s) ``(..., 3)`` into *workspace* (the driver's target clamp).

    Returns ``(point, was_clamped)``."""
    p = np.asarray(point, dtype=float)
    c = np.clip(p, workspace.lower, workspace.upper)
    return c, np.asarray(np.any(c != p, axis=-1))


def nearest_after(original: np.ndarray, point: np.ndarray, cut: int) -> tuple[int, float]:
    """I_con of one arm (Fig. 7): the point of *original* after the cut nearest to *point* (the modified
    segment's last point), and its distance; the last point when nothing follows the cut. Compared in the
    table plane (the first two coordinates)."""
    rest = np.asarray(original, dtype=float)[cut + 1 :, :2]
    d = np.linalg.norm(rest - np.asarray(point, dtype=float)[:2], axis=1)
    if not d.size:
        return len(original) - 1, 0.0
    k = int(np.argmin(d))
    return cut + 1 + k, float(d[k])


def shared_connect(per_arm: Mapping[str, tuple[int, float]]) -> int:
    """The one I_con every arm reconnects at: the index of the arm closest to its own trajectory."""
    return min(per_arm.values(), key=lambda index_distance: index_distance[1])[0]
