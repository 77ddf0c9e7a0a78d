"""``wamrt bench tracking`` on a short pass: the compliant terms (friction feed-forward + integral) make the
tool follow the commanded pose more closely on the MuJoCo plant with the model's friction.

Simulated time: the figures are the physics', the same on any host; nothing here depends on how long
the run takes. The assertions can fail: a wrong-signed or mis-scaled feed-forward, or an integral that
rings, gives the plain law's error or more.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from wamrt.arm.params import TORQUE_LIMIT
from wamrt.bench import tracking
from wamrt.drivers.wam import control
from wamrt.errors import WamrtError

POINTS = 30  # the first 3 s of the task line (of 10 s): about a second of wall clock per run


@pytest.fixture(scope="module")
def runs() -> tuple[tracking.Tracking, tracking.Tracking]:
    return tracking.compare(POINTS)


def test_the_compliant_terms_lower_the_tracking_error(runs):
    with_ff, plain = runs
    assert with_ff.tracking_rms < 0.75 * plain.tracking_rms, (with_ff.tracking_rms, plain.tracking_rms)
    assert with_ff.tracking_across_rms < 0.85 * plain.tracking_across_rms  # across the line too
    assert with_ff.tracking_max <= plain.tracking_max * 1.02
    # sane magnitudes: well under a millimetre RMS for both (a broken plant or law is far off)
    assert 1e-5 < with_ff.tracking_rms < plain.tracking_rms < 1e-3


def test_the_runs_stay_inside_the_limits(runs):
    for r in runs:
        assert r.saturated_cycles == 0
        assert np.all(np.array(r.max_abs_torque) < TORQUE_LIMIT)
        assert np.all(np.array(r.max_abs_integral) <= control.INTEGRAL_LIMIT)
        assert r.end_error < 0.02  # the arm got to the last point sent (the attractor's last mm: its tail)
    with_ff, plain = runs
    assert max(with_ff.max_abs_integral) > 0.0 and max(plain.max_abs_integral) == 0.0


def test_the_line_error_is_the_reference_s_own_path(runs):
    """Against the task line itself both runs are within 0.05 mm of their joint reference's own line error
    (the attractor cuts the joint-space corners of the straight line): that part is no torque law's."""
    for r in runs:
        assert abs(r.line_rms - r.reference_line_rms) < 5e-5, r
        assert r.reference_line_rms < 1e-3


def test_the_simulation_is_deterministic():
    gains = control.Gains.for_model("wam7w")
    assert tracking.simulate(gains, points=3) == tracking.simulate(gains, points=3)


def test_tracking_bench_writes_json(tmp_path, capsys):
    out = tmp_path / "tracking.json"
    assert tracking.main(out=str(out), count=3) == 0
    doc = json.loads(out.read_text())
    assert doc["benchmark"] == "tracking" and doc["params"]["points"] == 3
    assert {"cpu_model", "cpus", "usable_cpus", "load_average_1_5_15", "versions"} <= set(doc["host"])
    laws = [r["law"] for r in doc["runs"]]
    assert laws == ["feed-forward", "gravity + PD"]
    ratio = doc["ratio_without_over_with"]
    assert ratio["tracking_rms"] == doc["runs"][1]["tracking_rms"] / doc["runs"][0]["tracking_rms"]
    assert doc["params"]["gains"]["ki"] == (control.KI_RATE * control.Gains().kp).tolist()
    printed = capsys.readouterr().out
    assert printed.startswith("host: ") and "feed-forward" in printed and "ratio w/o ÷ with" in printed
    with pytest.raises(WamrtError, match="2 to 100 points"):
        tracking.main(out=str(out), count=1)
