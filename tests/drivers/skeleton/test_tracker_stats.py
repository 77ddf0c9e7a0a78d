"""The tracker's exact stand-ins for numpy's median, percentile, nonzero and boolean selection."""

from __future__ import annotations

import numpy as np
import pytest

from wamrt.drivers.skeleton import tracker as trk


def _arrays(rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for n in (1, 2, 3, 4, 5, 10, 11, 100, 101, 2000, 20001):
        out.append(rng.normal(1.5, 0.4, n))  # float64, as the tracker's points
        out.append(rng.normal(1.5, 0.4, n).astype(np.float32))
        out.append(rng.integers(0, 240, n))  # rows / columns
        out.append(np.round(rng.normal(2.0, 0.01, n), 3))  # many ties
        out.append(np.full(n, 0.7))
    return out


@pytest.mark.parametrize("seed", range(3))
def test_median_is_numpys(seed: int) -> None:
    for x in _arrays(np.random.default_rng(seed)):
        got, expected = trk.median(x), float(np.median(x))
        assert got == expected and type(got) is float, (x.dtype, len(x))


@pytest.mark.parametrize("seed", range(3))
def test_percentile_is_numpys(seed: int) -> None:
    for x in _arrays(np.random.default_rng(seed)):
        if x.dtype.kind != "f":
            continue
        for q in (0, 1, 25, 50, 65, 75, 99, 99.5, 100, 33.3):
            assert trk._percentile(x, q) == float(np.percentile(x, q)), (x.dtype, len(x), q)


def test_nan_and_empty_inputs_go_to_numpy() -> None:
    x = np.array([1.0, np.nan, 3.0])
    with np.errstate(invalid="ignore"):
        assert np.isnan(trk.median(x)) and np.isnan(trk._percentile(x, 50))
        for y in (np.array([np.inf, np.inf]), np.array([-np.inf, 1.0, np.inf, 2.0])):
            for q in (0, 50, 75, 100):
                np.testing.assert_equal(trk._percentile(y, q), float(np.percentile(y, q)))
            np.testing.assert_equal(trk.median(y), float(np.median(y)))
    with pytest.warns(RuntimeWarning):
        assert np.isnan(trk.median(np.zeros(0)))


def test_nonzero_and_select() -> None:
    rng = np.random.default_rng(1)
    mask = rng.random((24, 32)) < 0.3
    rows, cols = trk._nonzero(mask)
    expected_rows, expected_cols = np.nonzero(mask)
    np.testing.assert_array_equal(rows, expected_rows)
    np.testing.assert_array_equal(cols, expected_cols)
    z = rng.random((24, 32))
    np.testing.assert_array_equal(trk._select(mask, z), z[mask])
    pts = rng.random((50, 3))
    sel = rng.random(50) < 0.5
    np.testing.assert_array_equal(trk._select(sel, pts), pts[sel])
