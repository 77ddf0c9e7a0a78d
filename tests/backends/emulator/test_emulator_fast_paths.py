"""The emulated arm's 2 ms paths give exactly what its general paths give.

The cached GET P answer (one encoder read, a per-puck table) must send the frames that each puck's own
GET handling (``special_get``) sends, whatever the plant's state, after SET P, after a reboot; the routes
table must follow group changes; the plants' float encoders must equal their numpy ones.
"""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.arm.transmission import j2mp
from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.mujoco_model import dual_arm_scene, single_arm_scene
from wamrt.backends.emulator.mujoco_plant import MujocoScene
from wamrt.backends.emulator.plant import JointDynamicsPlant
from wamrt.puck import frames
from wamrt.puck.ids import Group, host_to, host_to_group
from wamrt.puck.properties import Stat
from wamrt.smallmat import extrapolated_map, linear_map

GET_P = host_to_group(Group.WAM)


def ready_arm(plant=None) -> tuple[EmulatedArm, list[tuple[int, bytes]]]:  # type: ignore[no-untyped-def]
    sent: list[tuple[int, bytes]] = []
    arm = EmulatedArm("wam7w", plant, send=lambda i, d: sent.append((i, d)), wake_delay=0.0)
    arm.send_many = lambda batch: sent.extend(batch)
    for puck in arm.pucks.values():
        puck.stat = Stat.READY
    return arm, sent


def general_answer(arm: EmulatedArm) -> list[tuple[int, bytes]]:
    out = []
    for puck in arm.pucks.values():
        arm._angles = None  # the general path's encoder read, at the same instant
        out.extend(puck.special_get("P") or [])
    return out


@pytest.mark.parametrize("seed", range(5))
def test_the_cached_get_p_answer_is_the_pucks_own(seed: int) -> None:
    rng = np.random.default_rng(seed)
    plant = JointDynamicsPlant("wam7w", q0=rng.uniform(-1.5, 1.5, 7))
    plant._qd[:] = rng.normal(0, 1, 7)
    plant.step(0.001, now=0.0)
    arm, sent = ready_arm(plant)
    arm.clock = lambda: 0.0017  # type: ignore[method-assign]  # a request between steps: encoders carried on
    for puck in arm.pucks.values():
        puck._offset = int(rng.integers(-(1 << 20), 1 << 20))
    arm.on_frame(GET_P, frames.encode_get(48))
    arm._now = 0.0017
    assert len(sent) == 7 and sent == general_answer(arm)


def test_set_p_and_a_reboot_invalidate_the_cached_answer() -> None:
    arm, sent = ready_arm()
    arm.clock = lambda: 0.0  # type: ignore[method-assign]
    arm.on_frame(GET_P, frames.encode_get(48))
    first = list(sent)
    sent.clear()
    arm.on_frame(host_to(3), frames.encode_set(48, 123456))  # SET P on puck 3 redefines its counter
    arm.on_frame(GET_P, frames.encode_get(48))
    assert sent[2] != first[2] and frames.decode_position(sent[2][1])[0] == 123456
    assert sent[:2] == first[:2]
    sent.clear()
    arm.pucks[5].power_off()  # a silent puck: the general path answers, without it
    arm.on_frame(GET_P, frames.encode_get(48))
    assert [i for i, _ in sent] == [i for i, _ in first if i != first[4][0]]


def test_routes_follow_group_changes() -> None:
    arm, sent = ready_arm()
    arm.clock = lambda: 0.0  # type: ignore[method-assign]
    arm.on_frame(GET_P, frames.encode_get(48))
    assert len(sent) == 7
    sent.clear()
    arm.on_frame(host_to(2), frames.encode_set(28, 9))  # puck 2 leaves group 4 (GRPC = 9)
    arm.on_frame(GET_P, frames.encode_get(48))
    assert len(sent) == 6 and all((i >> 5) & 0x1F != 2 for i, _ in sent)


@pytest.mark.parametrize("model", ["wam7w", "wam7g", "wam4"])
def test_generated_maps_equal_numpy(model: str) -> None:
    rng = np.random.default_rng(1)
    m = j2mp(model)
    x, v = rng.normal(size=m.shape[0]), rng.normal(size=m.shape[0])
    assert np.allclose(linear_map(m)(x.tolist()), m @ x, atol=1e-12)
    assert np.allclose(extrapolated_map(m)(x.tolist(), v.tolist(), 0.003), m @ (x + 0.003 * v), atol=1e-12)


@pytest.mark.parametrize("spec", [single_arm_scene(bottles=False), dual_arm_scene(bottles=False)])
def test_mujoco_float_encoders_equal_the_numpy_ones(spec) -> None:  # type: ignore[no-untyped-def]
    scene = MujocoScene(spec)
    for arm in scene.arms.values():
        scene.data.qvel[arm._dadr] = np.linspace(-1, 1, 7)
    scene.advance(0.0025, now=10.0)  # two steps and a carry
    for arm in scene.arms.values():
        ahead = 0.0013
        expected = arm._j2mp @ (scene.data.qpos[arm._qadr] + scene.data.qvel[arm._dadr] * (scene.carry + ahead))
        assert np.allclose(arm.motor_angle_list(10.0 + ahead), expected, atol=1e-12)
        assert np.allclose(arm.motor_angle_list(10.1), arm.motor_angle_list(10.005), atol=0)  # at most 5 ms ahead
