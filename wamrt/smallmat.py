"""Small fixed matrices as straight-line Python functions, for code that runs every 2 ms.

A 7×7 joint↔motor transform has at most three non-zero entries a row. numpy's per-call overhead (a few µs
on warm caches, several times that on the cold caches a sleeping 2 ms loop wakes up to) exceeds the work
of such a product, so the control loop and the emulated pucks apply these matrices as one generated
expression per row over Python floats. The functions are generated from the matrices' numbers only (the
``repr`` of a float reads back exactly), so they compute what ``matrix @ x`` computes, up to the order of
additions; tests compare them with numpy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

Vector = Sequence[float]


def _rows(matrix: ArrayLike) -> list[list[tuple[int, float]]]:
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or not np.all(np.isfinite(m)):
        raise ValueError(f"a finite 2-D matrix is needed, not shape {m.shape}")
    return [[(j, float(v)) for j, v in enumerate(row) if v != 0.0] for row in m]


def _compile(terms: list[str], args: str) -> Callable[..., list[float]]:
    code = f"lambda {args}: [{', '.join(terms)}]"
    return eval(code, {"__builtins__": {}})  # generated from float literals only


def linear_map(matrix: ArrayLike) -> Callable[[Vector], list[float]]:
    """``f(x) = matrix @ x`` as a list of Python floats."""
    terms = [" + ".join(f"{v!r} * x[{j}]" for j, v in row) or "0.0" for row in _rows(matrix)]
    return _compile(terms, "x")


def extrapolated_map(matrix: ArrayLike) -> Callable[[Vector, Vector, float], list[float]]:
    """``f(q, qd, dt) = matrix @ (q + qd·dt)``: positions carried forward *dt* at speed *qd*, transformed."""
    terms = [" + ".join(f"{v!r} * (q[{j}] + qd[{j}] * dt)" for j, v in row) or "0.0" for row in _rows(matrix)]
    return _compile(terms, "q, qd, dt")
