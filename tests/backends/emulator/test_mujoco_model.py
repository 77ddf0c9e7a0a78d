"""The MuJoCo model: frames equal libbarrett's DH frames, dynamics from the same numbers, the scene."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from wamrt.arm.kinematics import frames
from wamrt.arm.params import SHOULDER_HEIGHT, arm_params
from wamrt.backends.emulator.mujoco_model import ArmPlacement, SceneSpec, compile_scene, dual_arm_scene
from wamrt.backends.emulator.mujoco_plant import MujocoScene


def _body_pose(m: mujoco.MjModel, d: mujoco.MjData, name: str) -> np.ndarray:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    t = np.eye(4)
    t[:3, :3] = d.xmat[i].reshape(3, 3)
    t[:3, 3] = d.xpos[i]
    return t


@pytest.mark.parametrize("model", ["wam7w", "wam4", "wam7g"])
def test_every_body_frame_is_its_dh_frame(model: str) -> None:
    p = arm_params(model)  # type: ignore[arg-type]
    m = compile_scene(SceneSpec(arms=(ArmPlacement("a", model),), table=False))  # type: ignore[arg-type]
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    base = np.eye(4)
    base[2, 3] = SHOULDER_HEIGHT
    worst = 0.0
    for _ in range(100):
        q = rng.uniform(p.lower, p.upper)
        d.qpos[: p.n] = q
        mujoco.mj_kinematics(m, d)
        for i, f in enumerate(frames(q, model), start=1):  # type: ignore[arg-type]
            worst = max(worst, np.abs(_body_pose(m, d, f"a/link{i}") - base @ f).max())
    assert worst < 1e-9


def test_second_arm_faces_the_first() -> None:
    m = compile_scene(dual_arm_scene())
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    b1, b2 = _body_pose(m, d, "arm1/base"), _body_pose(m, d, "arm2/base")
    assert np.allclose(b2[:3, 3], [1.3, 0, SHOULDER_HEIGHT]) and np.allclose(b2[:3, 0], -b1[:3, 0])


def test_inertials_and_joint_properties_come_from_wam_params() -> None:
    p = arm_params("wam7w")
    m = compile_scene(SceneSpec(table=False))
    for i in range(7):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"arm1/link{i + 1}")
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"arm1/j{i + 1}")
        assert m.body_mass[b] == pytest.approx(p.mass[i])
        assert np.allclose(m.body_ipos[b], p.com[i])
        assert np.allclose(m.jnt_range[j], [p.lower[i], p.upper[i]])
        assert m.dof_armature[m.jnt_dofadr[j]] == pytest.approx(p.armature[i])
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"arm1/a{i + 1}")
        assert np.allclose(m.actuator_ctrlrange[a], [-p.torque_limit[i], p.torque_limit[i]])


def test_bottles_stand_still_unless_pushed() -> None:
    scene = MujocoScene(dual_arm_scene())
    start = scene.bottle_positions()
    scene.step(2000)  # 2 s of simulated time, arms braked at home
    assert scene.bottles_knocked() == []
    for name, pos in scene.bottle_positions().items():
        assert np.linalg.norm(pos - start[name]) < 1e-3, name
    assert set(start) == {"C1", "D1", "C2", "D2"}
    assert np.allclose(start["C2"][:2], [0.8, 0.0]) and np.allclose(start["D2"][:2], [0.8, -0.2])


def test_a_bottle_pushed_over_counts_as_knocked() -> None:
    scene = MujocoScene(dual_arm_scene())
    body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, "bottle/C1")
    scene.data.xfrc_applied[body] = [0, 3.0, 0, 0, 0, 0]  # a push towards +y, away from the others
    scene.step(300)
    scene.data.xfrc_applied[body] = 0
    scene.step(700)
    assert scene.bottles_knocked() == ["C1"]


def test_the_scene_model_has_the_kinematic_gravity_model() -> None:
    from wamrt.arm.kinematics import gravity_torques

    scene = MujocoScene(SceneSpec(table=False))
    plant = scene.arms["arm1"]
    p = arm_params("wam7w")
    rng = np.random.default_rng(3)
    for _ in range(30):
        q = rng.uniform(p.lower, p.upper)
        plant.set_joint_positions(q)
        assert np.abs(plant.gravity_torques() - gravity_torques(q, "wam7w")).max() < 1e-9


def test_one_arm_of_the_dual_scene_alone_is_where_the_dual_scene_puts_it() -> None:
    """``dual_arm_scene(only=...)``: one emulator process per arm, each with that arm and its own bottles."""
    whole = MujocoScene(dual_arm_scene())
    for arm, bottles in (("arm1", {"C1", "D1"}), ("arm2", {"C2", "D2"})):
        part = MujocoScene(dual_arm_scene(only=arm))
        assert list(part.arms) == [arm] and set(part.bottle_positions()) == bottles
        for name, pos in part.bottle_positions().items():
            assert np.allclose(pos, whole.bottle_positions()[name])
        assert np.allclose(part.arms[arm].tool_position(), whole.arms[arm].tool_position())
    with pytest.raises(ValueError, match="arm1 and arm2"):
        dual_arm_scene(only="arm3")
