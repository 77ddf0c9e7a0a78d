"""The MuJoCo model of the WAM and the paper's scene, generated with ``mujoco.MjSpec`` from
:mod:`wamrt.drivers.wam_params` (the numbers the kinematics code uses too).

Recipe of wam-model.md §4.1: body i is DH frame i, placed in body i−1 at ``Tz(d)·Tx(a)·Rx(α)``; hinge i
rotates about z of frame i−1, i.e. at ``(−a, −d·sinα, −d·cosα)`` about ``(0, sinα, cosα)`` in body i;
libbarrett's COM and inertia about the COM drop in unchanged; reflected rotor inertia is ``armature``.
Geoms are capsules around the link centre lines (radii are rough, §4.1), placed by forward kinematics
of the zero pose so they follow the DH frames exactly.

Scene (DESIGN.md §4): tabletop at z = 0, 1.3 m × 1.3 m; each WAM's mounting plate on the tabletop,
robot frame x towards the table centre; bottles r 0.035 m, h 0.20 m, free bodies.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from wamrt.drivers.kinematics import frames
from wamrt.drivers.puck.units import Model
from wamrt.drivers.wam_params import SHOULDER_HEIGHT, ArmParams, arm_params

TABLE_SIZE = 1.3
BOTTLE_RADIUS = 0.035
BOTTLE_HEIGHT = 0.20
BOTTLE_MASS = 0.3
TOOL_RADIUS = 0.04

# Collision classes: arms touch bottles, bottles touch each other and the table; an arm never collides
# with itself or the table (its base stands on it).
ARM_CONTYPE, ARM_CONAFFINITY = 2, 4
BOTTLE_CONTYPE, BOTTLE_CONAFFINITY = 4, 2 | 4
TABLE_CONTYPE, TABLE_CONAFFINITY = 1, 4


@dataclass(frozen=True)
class ArmPlacement:
    """One WAM in the scene: its name, model, mounting-plate position (world) and heading."""

    name: str = "arm1"
    model: Model = "wam7w"
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0  # rotation of the robot frame about world z

    def to_world(self, xy: tuple[float, float]) -> tuple[float, float]:
        """A point given in this robot's frame (x towards the table centre), in world coordinates."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return (self.pos[0] + c * xy[0] - s * xy[1], self.pos[1] + s * xy[0] + c * xy[1])


@dataclass(frozen=True)
class Bottle:
    name: str
    xy: tuple[float, float]  # world
    radius: float = BOTTLE_RADIUS
    height: float = BOTTLE_HEIGHT
    mass: float = BOTTLE_MASS


@dataclass(frozen=True)
class SceneSpec:
    arms: tuple[ArmPlacement, ...] = (ArmPlacement(),)
    bottles: tuple[Bottle, ...] = ()
    table: bool = True
    timestep: float = 1e-3


def single_arm_scene(timestep: float = 1e-3, bottles: bool = True, model: Model = "wam7w") -> SceneSpec:
    """The paper's single-arm task: line A1 (0.5, 0.4) → B1 (0.5, −0.4), bottles at C1, D1 (§4)."""
    arm = ArmPlacement("arm1", model)
    b = (Bottle("C1", arm.to_world((0.5, 0.0))), Bottle("D1", arm.to_world((0.5, -0.2)))) if bottles else ()
    return SceneSpec(arms=(arm,), bottles=b, timestep=timestep)


def dual_arm_scene(timestep: float = 1e-3, bottles: bool = True, only: str | None = None) -> SceneSpec:
    """Two WAMs facing each other across the table; each arm's task line and bottles in its own frame.

    *only* (``"arm1"`` / ``"arm2"``): that arm alone, where the dual scene puts it, with its own two bottles
    (bottles C1, D1 / C2, D2). Two such scenes in two processes emulate the dual rig on a host that cannot
    run both arms in one: the arms' paths stay 0.3 m apart, so only arm-arm contact is not modelled.
    """
    a1 = ArmPlacement("arm1")
    a2 = ArmPlacement("arm2", pos=(TABLE_SIZE, 0.0, 0.0), yaw=np.pi)
    b = (
        Bottle("C1", a1.to_world((0.5, 0.0))),
        Bottle("D1", a1.to_world((0.5, -0.2))),
        Bottle("C2", a2.to_world((0.5, 0.0))),
        Bottle("D2", a2.to_world((0.5, 0.2))),
    )
    arms = (a1, a2)
    if only is not None:
        if only not in ("arm1", "arm2"):
            raise ValueError(f"the dual-arm scene has arm1 and arm2, not {only!r}")
        arms = tuple(a for a in arms if a.name == only)
        b = tuple(x for x in b if x.name.endswith(only[-1]))
    return SceneSpec(arms=arms, bottles=b if bottles else (), timestep=timestep)


def _rx(alpha: float) -> list[float]:
    return [float(np.cos(alpha / 2)), float(np.sin(alpha / 2)), 0.0, 0.0]


# Capsules along the links, as (body index 0..n, start, end, radius) with points in the ZERO pose's
# base frame (arm straight up: shoulder at the origin, elbow at z 0.55, wrist centre at z 0.85).
def _link_capsules(p: ArmParams) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
    caps = [
        (1, np.array([0, 0, -0.08]), np.array([0, 0, 0.08]), 0.1),  # shoulder housing
        (3, np.array([0.045, 0, 0.12]), np.array([0.045, 0, 0.55]), 0.05),  # upper arm
    ]
    if p.n == 4:
        caps.append((4, np.array([0, 0, 0.55]), np.array([0, 0, 0.55 + p.tool_offset]), 0.04))
    else:
        wrist = 0.55 + p.dh[4, 2]  # wrist centre
        caps += [
            (4, np.array([0, 0, 0.55]), np.array([0, 0, wrist - 0.06]), 0.04),  # forearm
            (5, np.array([0, 0, wrist - 0.06]), np.array([0, 0, wrist]), 0.05),  # wrist housing
            (6, np.array([0, 0, wrist]), np.array([0, 0, wrist + p.dh[6, 2] - 0.012]), 0.035),
        ]
    return caps


def add_arm(spec: mujoco.MjSpec, place: ArmPlacement) -> None:
    """The WAM *place* describes, as a chain of bodies ``{name}/link1..n`` under ``{name}/base``."""
    p = arm_params(place.model)
    pre = f"{place.name}/"
    shoulder = [place.pos[0], place.pos[1], place.pos[2] + SHOULDER_HEIGHT]
    base = spec.worldbody.add_body(name=pre + "base", pos=shoulder, quat=_yaw(place.yaw))
    base.add_geom(  # base tower down to the mounting plate
        name=pre + "tower", type=mujoco.mjtGeom.mjGEOM_CYLINDER, fromto=[0, 0, -SHOULDER_HEIGHT, 0, 0, -0.1],
        size=[0.09, 0, 0], rgba=[0.3, 0.3, 0.35, 1], contype=ARM_CONTYPE, conaffinity=ARM_CONAFFINITY,
    )  # fmt: skip
    zero = [np.eye(4), *frames(np.zeros(p.n), place.model)]
    caps = _link_capsules(p)
    parent = base
    for i in range(p.n):
        a, alpha, d = p.dh[i]
        body = parent.add_body(name=f"{pre}link{i + 1}", pos=[a, 0, d], quat=_rx(alpha))
        body.add_joint(
            name=f"{pre}j{i + 1}", type=mujoco.mjtJoint.mjJNT_HINGE,
            pos=[-a, -d * np.sin(alpha), -d * np.cos(alpha)], axis=[0, np.sin(alpha), np.cos(alpha)],
            range=[p.lower[i], p.upper[i]], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=p.armature[i], damping=p.damping[i], frictionloss=p.friction[i],
        )  # fmt: skip
        body.mass = p.mass[i]
        body.ipos = p.com[i]
        body.fullinertia = p.inertia[i]
        body.explicitinertial = True
        inv = np.linalg.inv(zero[i + 1])
        for k, start, end, radius in caps:
            if k == i + 1:
                s, e = (inv @ np.append(start, 1))[:3], (inv @ np.append(end, 1))[:3]
                body.add_geom(
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*s, *e], size=[radius, 0, 0],
                    rgba=[0.75, 0.75, 0.78, 1], contype=ARM_CONTYPE, conaffinity=ARM_CONAFFINITY,
                    density=0, mass=0,
                )  # fmt: skip
        parent = body
    tool_z = p.tool_offset
    parent.add_geom(  # tool plate
        name=pre + "toolplate", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0, 0, tool_z - 0.005],
        size=[TOOL_RADIUS, 0.005, 0], rgba=[0.2, 0.4, 0.8, 1], contype=ARM_CONTYPE,
        conaffinity=ARM_CONAFFINITY, density=0, mass=0,
    )  # fmt: skip
    parent.add_site(name=pre + "tool", pos=[0, 0, tool_z], size=[0.01, 0, 0])
    for i in range(p.n):
        spec.add_actuator(
            name=f"{pre}a{i + 1}", target=f"{pre}j{i + 1}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE, ctrlrange=[-p.torque_limit[i], p.torque_limit[i]],
            gainprm=[1] + [0] * 9,
        )  # fmt: skip


def _yaw(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def add_bottle(spec: mujoco.MjSpec, b: Bottle) -> None:
    body = spec.worldbody.add_body(name=f"bottle/{b.name}", pos=[b.xy[0], b.xy[1], b.height / 2])
    body.add_freejoint(name=f"bottle/{b.name}/free")
    body.add_geom(
        name=f"bottle/{b.name}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[b.radius, b.height / 2, 0],
        mass=b.mass, rgba=[0.2, 0.7, 0.3, 0.9], condim=6, friction=[0.6, 0.01, 0.001],
        solref=[0.01, 1], solimp=[0.9, 0.95, 0.001, 0.5, 2], contype=BOTTLE_CONTYPE,
        conaffinity=BOTTLE_CONAFFINITY,
    )  # fmt: skip


def build(scene: SceneSpec) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = "wamrt_scene"
    spec.compiler.degree = False  # every angle here is in radians (wam-model.md §7 pitfall)
    spec.option.timestep = scene.timestep
    spec.option.gravity = [0, 0, -9.81]
    spec.worldbody.add_light(pos=[0.65, 0, 2.5], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    if scene.table:
        half = TABLE_SIZE / 2
        spec.worldbody.add_geom(
            name="table", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[half, 0, -0.02], size=[half, half, 0.02],
            rgba=[0.55, 0.42, 0.3, 1], contype=TABLE_CONTYPE, conaffinity=TABLE_CONAFFINITY,
            friction=[0.6, 0.01, 0.001],
        )  # fmt: skip
    spec.worldbody.add_camera(name="top", pos=[TABLE_SIZE / 2, 0, 2.2], quat=[1, 0, 0, 0], fovy=45)
    spec.worldbody.add_camera(
        name="side", pos=[0.65, -1.9, 1.0], xyaxes=[1, 0, 0, 0, 0.45, 0.9], fovy=45
    )  # fmt: skip
    for place in scene.arms:
        add_arm(spec, place)
    for b in scene.bottles:
        add_bottle(spec, b)
    return spec


def compile_scene(scene: SceneSpec) -> mujoco.MjModel:
    return build(scene).compile()
