"""Helpers shared by the benchmarks: percentiles, versions, atomic JSON output."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

from wamrt.errors import WamrtError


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
    """Write *doc* to *out* atomically (temp file in the same directory, then ``os.replace``)."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path
