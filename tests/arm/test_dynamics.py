"""ArmDynamics (MuJoCo, bare-arm model of wamrt.arm.mjcf) against the numpy DH reference."""

from __future__ import annotations

import threading

import mujoco
import numpy as np
import pytest

from wamrt.arm import kinematics as kin
from wamrt.arm import mjcf as wam_mjcf
from wamrt.arm.dynamics import ArmDynamics, Dynamics, ReferenceDynamics
from wamrt.arm.models import Model
from wamrt.arm.params import GRAVITY, arm_params

MODELS: list[Model] = ["wam7w", "wam7g", "wam4"]
TOL = 1e-9


def random_poses(model: Model, count: int = 200, seed: int = 5) -> np.ndarray:
    p = arm_params(model)
    return np.random.default_rng(seed).uniform(p.lower, p.upper, (count, p.n))


@pytest.fixture(scope="module", params=MODELS)
def model(request: pytest.FixtureRequest) -> Model:
    return request.param


def test_bare_arm_has_the_arm_and_nothing_else(model: Model) -> None:
    p = arm_params(model)
    m = wam_mjcf.bare_arm(model)
    assert m.nq == m.nv == m.nu == p.n
    assert m.nbody == p.n + 2  # world, base, link1..n
    assert m.nlight == 0 and m.ncam == 0
    assert np.allclose(m.opt.gravity, [0, 0, -GRAVITY])
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite)}
    assert names == {wam_mjcf.TOOL_SITE, wam_mjcf.ELBOW_SITE, wam_mjcf.BEYOND_SITE}
    for i in range(p.n):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i + 1}")
        assert m.body_mass[b] == pytest.approx(p.mass[i])  # link 7 with the 0.6 kg tool for 7-DOF models
        assert np.allclose(m.body_ipos[b], p.com[i])


def test_bare_arm_bodies_are_the_dh_frames_in_the_base_frame(model: Model) -> None:
    m = wam_mjcf.bare_arm(model)
    d = mujoco.MjData(m)
    worst = 0.0
    for q in random_poses(model, 50):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for i, f in enumerate(kin.frames(q, model), start=1):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link{i}")
            worst = max(worst, np.abs(d.xmat[b].reshape(3, 3) - f[:3, :3]).max(), np.abs(d.xpos[b] - f[:3, 3]).max())
    assert worst < TOL


def test_gravity_matches_the_reference(model: Model) -> None:
    dyn = ArmDynamics(model)
    out = np.empty(dyn.n)
    for q in random_poses(model):
        ref = kin.gravity_torques(q, model)
        np.testing.assert_allclose(dyn.gravity(q), ref, rtol=0, atol=TOL)
        assert dyn.gravity(q, out=out) is out
        np.testing.assert_allclose(out, ref, rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.gravity_floats(q), ref, rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.gravity(q.tolist()), ref, rtol=0, atol=TOL)  # any sequence of n angles


def test_tool_position_and_jacobian_match_the_reference(model: Model) -> None:
    dyn = ArmDynamics(model)
    jac = np.empty((6, dyn.n))
    tool = np.empty(3)
    for q in random_poses(model):
        np.testing.assert_allclose(dyn.tool_position(q), kin.tool_position(q, model), rtol=0, atol=TOL)
        assert dyn.tool_position(q, out=tool) is tool
        np.testing.assert_allclose(tool, kin.tool_position(q, model), rtol=0, atol=TOL)
        ref = kin.jacobian(q, model)
        got = dyn.jacobian(q)
        assert got.shape == (6, dyn.n)
        np.testing.assert_allclose(got, ref, rtol=0, atol=TOL)
        assert dyn.jacobian(q, out=jac) is jac
        np.testing.assert_allclose(jac, ref, rtol=0, atol=TOL)


def test_elbow_points_match_the_reference(model: Model) -> None:
    dyn = ArmDynamics(model)
    for q in random_poses(model):
        elbow, beyond = dyn.elbow_points(q)
        ref_elbow, ref_beyond = kin.elbow_points(q, model)
        np.testing.assert_allclose(elbow, ref_elbow, rtol=0, atol=TOL)
        np.testing.assert_allclose(beyond, ref_beyond, rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.elbow_floats(q.tolist()), [*ref_elbow, *ref_beyond], rtol=0, atol=TOL)
        np.testing.assert_allclose(dyn.elbow_points(q[:4])[1], ref_beyond, rtol=0, atol=TOL)  # J1..J4 suffice


def test_elbow_points_after_a_full_pose_ignore_the_wrist() -> None:
    dyn = ArmDynamics("wam7w")
    q = random_poses("wam7w", 2)
    dyn.gravity(q[0])  # leaves J5..J7 of pose 0 in qpos
    elbow, beyond = dyn.elbow_points(q[1][:4])
    np.testing.assert_allclose(beyond, kin.elbow_points(q[1])[1], rtol=0, atol=TOL)
    np.testing.assert_allclose(elbow, kin.elbow_points(q[1])[0], rtol=0, atol=TOL)


def test_other_beyond_distances() -> None:
    q = random_poses("wam7w", 20)
    dyn = ArmDynamics("wam7w", beyond=0.2)
    for x in q:
        np.testing.assert_allclose(dyn.elbow_points(x)[1], kin.elbow_points(x, beyond=0.2)[1], rtol=0, atol=TOL)


def test_results_do_not_alias_mjdata() -> None:
    dyn = ArmDynamics("wam7w")
    q0, q1 = random_poses("wam7w", 2)
    results = [dyn.gravity(q0), dyn.tool_position(q0), dyn.jacobian(q0), *dyn.elbow_points(q0)]
    kept = [r.copy() for r in results]
    dyn.gravity(q1), dyn.tool_position(q1), dyn.jacobian(q1), dyn.elbow_points(q1)
    for r, k in zip(results, kept, strict=True):
        np.testing.assert_array_equal(r, k)
    assert not np.shares_memory(results[0], dyn.mj_data.qfrc_bias)
    assert not any(np.shares_memory(r, dyn.mj_data.site_xpos) for r in results[1:])


def test_wrong_number_of_angles_raises() -> None:
    dyn = ArmDynamics("wam4")
    with pytest.raises(ValueError):
        dyn.gravity(np.zeros(7))
    with pytest.raises(ValueError):
        ArmDynamics("wam7w").tool_position(np.zeros(4))


def test_one_instance_per_thread() -> None:
    """Each thread its own ArmDynamics (MjData is scratch space): concurrent use stays exact."""
    poses = random_poses("wam7w", 300, seed=9)
    expected = [kin.gravity_torques(q) for q in poses]
    errors: list[float] = []

    def work() -> None:
        dyn = ArmDynamics("wam7w")
        worst = 0.0
        for _ in range(3):
            for q, g in zip(poses, expected, strict=True):
                worst = max(worst, float(np.abs(dyn.gravity(q) - g).max()))
        errors.append(worst)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(errors) == 3 and max(errors) < TOL


def test_reference_dynamics_is_the_numpy_code(model: Model) -> None:
    ref: Dynamics = ReferenceDynamics(model)
    fast: Dynamics = ArmDynamics(model)
    q = random_poses(model, 1)[0]
    np.testing.assert_array_equal(ref.gravity(q), kin.gravity_torques(q, model))
    np.testing.assert_array_equal(ref.jacobian(q), kin.jacobian(q, model))
    np.testing.assert_array_equal(ref.tool_position(q), kin.tool_position(q, model))
    np.testing.assert_array_equal(ref.elbow_points(q)[1], kin.elbow_points(q, model)[1])
    assert ref.beyond == fast.beyond == wam_mjcf.ELBOW_BEYOND
