"""``wamrt sim export-mjcf``: the emulator's MuJoCo scene as a file MuJoCo's own viewer opens."""

from __future__ import annotations

import mujoco
import pytest

from wamrt.cli import main


def _names(m: mujoco.MjModel, obj: mujoco.mjtObj, n: int) -> set[str]:
    return {mujoco.mj_id2name(m, obj, i) for i in range(n)}


def test_single_arm_scene_loads_with_its_joints_and_both_bottles(tmp_path, capsys) -> None:
    out = tmp_path / "scene.xml"
    assert main(["sim", "export-mjcf", str(out)]) == 0
    assert "python -m mujoco.viewer --mjcf" in capsys.readouterr().out
    m = mujoco.MjModel.from_xml_path(str(out))
    joints = _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    assert {f"arm1/j{i}" for i in range(1, 8)} | {"bottle/C1/free", "bottle/D1/free"} == joints
    assert {"bottle/C1", "bottle/D1", "table"} <= _names(m, mujoco.mjtObj.mjOBJ_GEOM, m.ngeom)
    assert m.nu == 7 and m.opt.timestep == pytest.approx(1e-3)
    assert [p.name for p in tmp_path.iterdir()] == ["scene.xml"]  # atomic: no temporary file left


def test_dual_scene_and_one_arm_of_it(tmp_path) -> None:
    out = tmp_path / "dual.xml"
    assert main(["sim", "export-mjcf", str(out), "--dual"]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    joints = _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    assert {"arm1/j7", "arm2/j7"} <= joints and {f"bottle/{b}/free" for b in ("C1", "D1", "C2", "D2")} <= joints
    one = tmp_path / "arm2.xml"
    assert main(["sim", "export-mjcf", str(one), "--dual", "--scene-arm", "2", "--no-bottles"]) == 0
    m = mujoco.MjModel.from_xml_path(str(one))
    assert _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt) == {f"arm2/j{i}" for i in range(1, 8)}
    wam4 = tmp_path / "wam4.xml"
    assert main(["sim", "export-mjcf", str(wam4), "--model", "wam4"]) == 0
    assert mujoco.MjModel.from_xml_path(str(wam4)).nu == 4


def test_refuses_to_overwrite_without_force(tmp_path, capsys) -> None:
    out = tmp_path / "scene.xml"
    out.write_text("mine")
    assert main(["sim", "export-mjcf", str(out)]) == 2
    assert capsys.readouterr().err.strip() == f"wamrt: error: {out} exists (--force replaces it)"
    assert out.read_text() == "mine"
    assert main(["sim", "export-mjcf", str(out), "--force"]) == 0
    assert mujoco.MjModel.from_xml_path(str(out)).njnt == 9


def test_refuses_what_the_emulator_refuses(tmp_path, capsys) -> None:
    out = tmp_path / "x.xml"
    assert main(["sim", "export-mjcf", str(out), "--dual", "--model", "wam4"]) == 2
    assert main(["sim", "export-mjcf", str(out), "--scene-arm", "1"]) == 2
    assert not out.exists() and capsys.readouterr().err.count("wamrt: error:") == 2


def test_a_failed_write_leaves_the_old_file(small_fs, capsys) -> None:
    out = small_fs.path / "scene.xml"
    out.write_text("old")
    small_fs.fill()  # no space left: the write fails half way
    try:
        assert main(["sim", "export-mjcf", str(out), "--force"]) == 2
    finally:
        small_fs.free()
    assert "No space left on device" in capsys.readouterr().err
    assert out.read_text() == "old" and sorted(p.name for p in small_fs.path.iterdir()) == ["scene.xml"]
