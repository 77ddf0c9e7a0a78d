"""Helpers shared by the benchmarks: percentiles, versions, the host record, atomic JSON output.

Every benchmark prints :func:`host_line` before its figures and puts :func:`host_record` into its JSON, so
a figure always travels with the CPU model, the core count and the load it was measured under.
"""

from __future__ import annotations

import os
import platform
import sys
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


def _cpuinfo() -> dict[str, str]:
    """The first processor's fields in ``/proc/cpuinfo`` (empty where there is none)."""
    out: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if not line.strip():
                    break
                key, _, value = line.partition(":")
                out[key.strip().lower()] = value.strip()
    except OSError:
        pass
    return out


def cpu_model() -> str:
    """The CPU's model name as the kernel reports it, with family/model numbers where the name is vague (a
    VM's "AMD EPYC"), else what ``platform`` knows."""
    info = _cpuinfo()
    name = info.get("model name") or platform.processor() or platform.machine() or "unknown"
    if "cpu family" in info and "model" in info:
        name += f" (family {info['cpu family']}, model {info['model']})"
    return name


def cpu_mhz() -> float | None:
    """The first CPU's current clock [MHz] where ``/proc/cpuinfo`` says (a VM often reports the host's)."""
    try:
        return round(float(_cpuinfo()["cpu mhz"]), 1)
    except (KeyError, ValueError):
        return None


def load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def usable_cpus() -> int:
    """The cores this process may run on (its affinity: ``taskset -c 0`` gives 1), else the machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def host_record(**extra: Any) -> dict[str, Any]:
    """What a figure was measured on: CPU model, cores, load, Python, versions; *extra* (stress mode, ...)."""
    return {
        "cpu_model": cpu_model(),
        "cpu_mhz": cpu_mhz(),
        "cpus": os.cpu_count(),
        "usable_cpus": usable_cpus(),
        "load_average_1_5_15": load_average(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "switch_interval_s": sys.getswitchinterval(),
        "versions": {d: version_of(d) for d in ("wamrt", "numpy", "mujoco", "python-can", "eclipse-zenoh")},
        **extra,
    }


def host_line(record: dict[str, Any] | None = None) -> str:
    """One line for the console: ``host: AMD EPYC, 2 cores (2 usable), load 0.31 0.20 0.10, Python 3.11.7``."""
    r = record or host_record()
    load = r.get("load_average_1_5_15")
    load_s = " ".join(f"{x:.2f}" for x in load) if load else "unknown"
    extra = "".join(f", {k} {v}" for k, v in r.items() if k in ("stress", "pinned"))
    return (
        f"host: {r['cpu_model']}, {r['cpus']} cores ({r['usable_cpus']} usable), load {load_s}, "
        f"Python {r['python']}{extra}"
    )


def write_json(doc: dict[str, Any], out: str) -> Path:
    """Write *doc* to *out* atomically (see :mod:`wamrt.files`)."""
    return atomic_write_json(out, doc)
