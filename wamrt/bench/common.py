"""Helpers shared by the benchmarks: percentiles, versions, atomic JSON output."""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Any

from wamrt.errors import WamrtError
from wamrt.files import atomic_write_json


def percentiles(samples_us: list[float]) -> dict[str, float]:
    """p50/p90/p99 (linear interpolation) and max of latency samples, in µs."""
    xs = sorted(samples_us)
    if not xs:
        raise WamrtError("no round trip completed")

    def q(p: float) -> float:
        pos = p * (len(xs) - 1)
        lo = int(pos)
        hi = min(lo + 1, len(xs) - 1)
        return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)

    return {"p50": q(0.50), "p90": q(0.90), "p99": q(0.99), "max": xs[-1]}


def version_of(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def write_json(doc: dict[str, Any], out: str) -> Path:
    """Write *doc* to *out* atomically (see :mod:`wamrt.files`)."""
    return atomic_write_json(out, doc)
