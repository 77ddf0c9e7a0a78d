"""``wamrt samples`` and ``wamrt oni info`` from the command line, on real files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from wamrt.cli import main
from wamrt.messages import TrajectoryArm, TrajectoryRecord
from wamrt.sample import Sample
from wamrt.task import SINGLE
from wamrt.trajectories.store import TrajectoryStore, record_from_sample

ONI = Path(__file__).resolve().parents[1] / "data" / "oni" / "kinect_3dj_test.oni"


def stored(tmp_path: Path) -> str:
    line = np.column_stack([SINGLE.arm("arm1").line(), np.full(100, 0.15)])
    s = Sample.from_correction(line, 30, line[30] + np.linspace([0, 0, 0], [0.1, -0.2, 0], 10), 40)
    rec = record_from_sample(s, source="synthetic", task="single", arm_names=["arm1"], knocked=[], reward=-0.11)
    TrajectoryStore(tmp_path).save(rec)
    return rec.id


def test_samples_list_show_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rid = stored(tmp_path)
    assert main(["samples", "list", "--store", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert rid in out and "-0.110" in out and "1 trajectories" in out
    assert main(["samples", "show", rid, "--store", str(tmp_path)]) == 0
    assert "I_cut 30, I_con 40" in capsys.readouterr().out
    csv_path = tmp_path / "out.csv"
    assert main(["samples", "export", "--store", str(tmp_path), "--out", str(csv_path)]) == 0
    rows = list(csv.DictReader(csv_path.open()))
    assert len(rows) == 30 + 10 + 60 and {r["segment"] for r in rows} == {"original", "guided", "rest"}
    json_path = tmp_path / "out.json"
    assert main(["samples", "export", rid, "--format", "json", "--store", str(tmp_path), "--out", str(json_path)]) == 0
    assert json.loads(json_path.read_text())[0]["arms"]["arm1"]["cut"] == 30


def test_samples_show_plot_draws_the_record(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    rid = stored(tmp_path)
    png = tmp_path / "plots" / "sample.png"
    png.parent.mkdir()
    assert main(["samples", "show", rid, "--store", str(tmp_path), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {png}" in out and "I_cut 30, I_con 40" in out  # the plot and the summary
    with Image.open(png) as im:
        assert im.format == "PNG" and im.width > 300 and im.height > 200
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20) or []
    assert len(colours) > 20  # a drawing, not a blank page
    line = np.column_stack([SINGLE.arm("arm1").line(), np.full(100, 0.15)]).round(6).tolist()
    learned = TrajectoryRecord(
        id="learned-20261217T000000Z-abcdef",
        kind="learned",
        source="learned",
        task="single",
        created=1.0,
        arms={"arm1": TrajectoryArm(points=line)},
        method="HGL",
    )
    TrajectoryStore(tmp_path).save(learned)  # a learned trajectory, as the learner stores it: no original
    assert main(["samples", "show", learned.id, "--store", str(tmp_path), "--plot", str(tmp_path / "l.png")]) == 0
    assert main(["samples", "show", rid, "--store", str(tmp_path), "--plot", str(png.parent)]) == 2  # a directory
    err = capsys.readouterr().err
    assert err.startswith("wamrt: error: ") and len(err.strip().splitlines()) == 1


def test_samples_show_of_an_unknown_id_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["samples", "show", "sample-nope", "--store", str(tmp_path)]) == 2
    assert "no trajectory 'sample-nope'" in capsys.readouterr().err


@pytest.mark.skipif(not ONI.exists(), reason=f"{ONI} not present")
def test_oni_info(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["oni", "info", str(ONI)]) == 0
    out = capsys.readouterr().out
    assert "16zT" in out and "640x480" in out and "12 frames" in out
    bad = tmp_path / "bad.oni"
    bad.write_bytes(ONI.read_bytes()[:5000])
    assert main(["oni", "info", str(bad)]) == 2
    assert "bad.oni" in capsys.readouterr().err
