"""The task reward of eq. 5: R = −α·D_total − B, from the tool path's geometry.

D_total is the tool path length (m) and B the number of bottles knocked over; both are halved for the dual-arm
task (``Task.scale``). A bottle counts as knocked when the tool path (the polyline between the points, not only
its vertices) comes closer than ``task.clearance`` (bottle radius + tool radius) to the bottle's centre in the
table plane. A trajectory succeeds when B = 0.

Two implementations of the same geometry: readable functions over ``(..., N, d)`` paths (the reference), and a
fast kernel over time-major coordinates ``(d, T, M)`` used by the batched learners (:func:`terms_time_major`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from wamrt.task import Task

Paths = np.ndarray | Sequence[np.ndarray] | Mapping[str, np.ndarray]


@dataclass(frozen=True)
class RewardTerms:
    """Eq. 5 term by term over a batch: ``reward = −alpha·length − knocked`` (all already scaled)."""

    reward: np.ndarray
    length: np.ndarray  # D_total (m), times Task.scale
    knocked: np.ndarray  # B, times Task.scale
    success: np.ndarray  # no bottle knocked


def path_length(paths: np.ndarray) -> np.ndarray:
    """Length of each polyline: ``(..., N, d)`` → ``(...)``."""
    p = np.asarray(paths, dtype=float)
    return np.linalg.norm(np.diff(p, axis=-2), axis=-1).sum(axis=-1)


def polyline_distance(paths: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Smallest table-plane (x, y) distance from each polyline ``(..., N, d)`` to *point* (2,) → ``(...)``.

    Segment-to-point distance: project onto each segment, clip to its ends, take the nearest.
    """
    p = np.asarray(paths, dtype=float)[..., :2]
    c = np.asarray(point, dtype=float)
    if p.shape[-2] == 1:
        return np.linalg.norm(p[..., 0, :] - c, axis=-1)
    a, ab = p[..., :-1, :], np.diff(p, axis=-2)
    den = np.maximum((ab * ab).sum(axis=-1), np.finfo(float).tiny)
    t = np.clip(((c - a) * ab).sum(axis=-1) / den, 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - c, axis=-1).min(axis=-1)


def bottles_knocked(paths: np.ndarray, bottles: np.ndarray, clearance: float) -> np.ndarray:
    """Number of bottles (B, 2) whose centre the polyline passes closer than *clearance* to: ``(...)`` ints."""
    hits = [polyline_distance(paths, b) < clearance for b in np.asarray(bottles, dtype=float).reshape(-1, 2)]
    return np.sum(hits, axis=0, dtype=int) if hits else np.zeros(np.shape(paths)[:-2], dtype=int)


def arm_paths(task: Task, paths: Paths) -> list[np.ndarray]:
    """The per-arm path arrays in the task's arm order (an array alone is the single arm's)."""
    if isinstance(paths, Mapping):
        out = [np.asarray(paths[a.arm], dtype=float) for a in task.arms]
    elif isinstance(paths, np.ndarray) and len(task.arms) == 1:
        out = [np.asarray(paths, dtype=float)]
    else:
        out = [np.asarray(p, dtype=float) for p in paths]
    if len(out) != len(task.arms):
        raise ValueError(f"task {task.name!r} has {len(task.arms)} arm(s), got {len(out)} path set(s)")
    return out


def evaluate(task: Task, paths: Paths) -> RewardTerms:
    """Eq. 5 for a batch: per arm ``(..., N, 2|3)`` paths (arms may differ in N) → terms of shape ``(...)``."""
    per_arm = arm_paths(task, paths)
    length = sum(path_length(p) for p in per_arm)
    hits = sum(bottles_knocked(p, a.bottle_xy, task.clearance) for p, a in zip(per_arm, task.arms, strict=True))
    length, hits = np.asarray(length, dtype=float), np.asarray(hits)
    d_total, b = task.scale * length, task.scale * hits  # eq. 5: both halved in the dual task
    return RewardTerms(-task.alpha * d_total - b, d_total, b, hits == 0)


def reward(task: Task, paths: Paths) -> np.ndarray:
    """R = −α·D_total − B (eq. 5) for each trajectory of the batch."""
    return evaluate(task, paths).reward


# --- fast kernel: time-major coordinates, preallocated scratch, exact segment test only where needed ---------

# Relative margin on the working-precision quantities of the kernel's bounds: far above their rounding error
# (each is at most a few roundings from the vertices: ~4 units of roundoff), so the bounds stay conservative.
MARGIN = {
    np.dtype(np.float32): 64 * float(np.finfo(np.float32).eps),
    np.dtype(np.float64): 64 * float(np.finfo(float).eps),
}


class Pending:
    """Segments left to the exact test, collected over calls and tested together (fewer, larger numpy calls).

    Each entry: the key of (column, bottle) it may add a hit to, the segment's ends in float64, the bottle."""

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, ...]] = []

    def add(self, keys: np.ndarray, x: np.ndarray, y: np.ndarray, i: np.ndarray, col: np.ndarray, c: np.ndarray):
        ax, ay = x[i, col].astype(np.float64), y[i, col].astype(np.float64)
        bx, by = x[i + 1, col].astype(np.float64), y[i + 1, col].astype(np.float64)
        cx, cy = np.full(len(keys), c[0]), np.full(len(keys), c[1])
        self.parts.append((keys, ax, ay, bx, by, cx, cy))

    def hits(self, clearance: float, m: int, stride: int) -> np.ndarray:
        """Per column (*m* of them, keys ``j·stride + b``), the number of bottles b with at least one pending
        segment inside the clearance, by :func:`polyline_distance`'s own float64 arithmetic (the same operations
        in the same order, so the same bits)."""
        if not self.parts:
            return np.zeros(m, dtype=np.int64)
        keys, ax, ay, bx, by, cx, cy = (np.concatenate(a) for a in zip(*self.parts, strict=True))
        abx, aby = bx - ax, by - ay
        den = np.maximum(abx * abx + aby * aby, np.finfo(np.float64).tiny)
        t = np.clip(((cx - ax) * abx + (cy - ay) * aby) / den, 0.0, 1.0)
        ex, ey = ax + t * abx - cx, ay + t * aby - cy
        knocked = np.zeros(m * stride, dtype=bool)
        knocked[keys[np.sqrt(ex * ex + ey * ey) < clearance]] = True  # a bottle counts once per column
        return knocked.reshape(m, stride).sum(axis=1)


def scratch(n: int, m: int, dtype: np.dtype | type = np.float64) -> np.ndarray:
    """Scratch space for :func:`terms_time_major` on (d, n, up to m) coordinates; reuse it across calls."""
    return np.empty((4, n, m), dtype=dtype)


def terms_time_major(
    coords: np.ndarray, bottles: np.ndarray, clearance: float, work: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Path length and bottles knocked for time-major coordinates ``(d, T, M)`` (x, y first) → ``(M,)``, ``(M,)``.

    The same result as :func:`path_length` and :func:`bottles_knocked` on the same vertices (lengths to rounding;
    hits exactly: each is either certain from a vertex, or decided by :func:`polyline_distance`'s own float64
    arithmetic). Per bottle c: the nearest vertex first; clearly inside the clearance (by a margin far above
    rounding) is a hit. Otherwise, where the nearest point q of a segment is inside it, the segment is
    perpendicular to c − q, so for the end e nearer to q (|q − e| ≤ ℓ/2) |c − q|² = |c − e|² − |q − e|² ≥
    |c − e|² − ℓ_max²/4. A segment whose two ends are both at d² ≥ clearance² + ℓ_max²/4 therefore misses; only
    the other segments of the columns in between get the exact test. A bottle coordinate that is exactly 0 is
    not subtracted (:func:`wamrt.learning.batch.evaluate_params` passes coordinates relative to a bottle).
    """
    pending = Pending()
    m = coords.shape[2]
    bottles = np.asarray(bottles, dtype=float).reshape(-1, 2)
    length, hits = terms_pending(coords, bottles, clearance, work, pending)
    hits += pending.hits(clearance, m, max(len(bottles), 1))
    return length, hits


def terms_pending(
    coords: np.ndarray,
    bottles: np.ndarray,
    clearance: float,
    work: np.ndarray | None,
    pending: Pending,
    first_key: int = 0,
    key_stride: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`terms_time_major` with the exact tests left in *pending*: the hits returned are the certain ones;
    a pending segment of column j and bottle b (index into *bottles*) that hits adds one to column j, under the
    key ``first_key + j·key_stride + b`` (``key_stride`` default: the number of bottles)."""
    d, n, m = coords.shape
    dt = coords.dtype
    x, y = coords[0], coords[1]
    bottles = np.asarray(bottles, dtype=float).reshape(-1, 2)
    stride = len(bottles) if key_stride is None else key_stride
    hits = np.zeros(m, dtype=np.int64)
    if n < 2:  # one vertex: its distance (polyline_distance's special case)
        p = coords[:2, 0].astype(np.float64).T
        for c in bottles:
            hits += np.linalg.norm(p - c, axis=-1) < clearance
        return np.zeros(m), hits
    if work is None or work.dtype != dt or work.shape[0] < 4 or work.shape[1] < n or work.shape[2] < m:
        work = scratch(n, m, dt)
    seg, tmp, sq, d2 = work[0, : n - 1, :m], work[1, : n - 1, :m], work[2, :n, :m], work[3, :n, :m]
    np.subtract(x[1:], x[:-1], out=seg)
    np.multiply(seg, seg, out=seg)
    for k in range(1, d):
        np.subtract(coords[k, 1:], coords[k, :-1], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        np.add(seg, tmp, out=seg)
    longest2 = seg.max(axis=0)
    np.sqrt(seg, out=seg)
    length = seg.sum(axis=0, dtype=np.float64) if dt == np.float64 else seg.sum(axis=0).astype(np.float64)
    if not len(bottles):
        return length, hits
    margin = MARGIN[np.dtype(dt)]
    c2 = clearance * clearance
    sure2 = dt.type(c2 * (1.0 - 2.0 * margin))  # a vertex nearer than this is inside whatever the rounding
    # both ends beyond clearance² + ℓ_max²/4: the segment misses (above), bound rounded outwards
    far2 = (dt.type(c2) + dt.type(0.25) * longest2) * dt.type(1.0 + 2.0 * margin)
    last_cx = None
    for b, c in enumerate(bottles):
        if c[0] != last_cx:  # bottles in a row along y share (x − c_x)²
            if c[0] == 0.0:
                np.multiply(x, x, out=sq)
            else:
                np.subtract(x, dt.type(c[0]), out=sq)
                np.multiply(sq, sq, out=sq)
            last_cx = c[0]
        if c[1] == 0.0:
            np.multiply(y, y, out=d2)
        else:
            np.subtract(y, dt.type(c[1]), out=d2)
            np.multiply(d2, d2, out=d2)
        np.add(d2, sq, out=d2)
        near2 = d2.min(axis=0)
        hit = near2 < sure2
        live = near2 < far2
        live &= ~hit
        maybe = np.flatnonzero(live)
        if maybe.size:
            # only segments with an end inside the same bound can come within the clearance: test those pairs
            if 8 * maybe.size > m:  # many columns (a collapsed search hugging a bottle): one dense pass is cheaper
                near = d2 < far2
                pair = near[:-1] | near[1:]
                pair &= live
                i, col = np.nonzero(pair)
            else:
                near = d2[:, maybe] < far2[maybe]
                i, j = np.nonzero(near[:-1] | near[1:])
                col = maybe[j]
            pending.add(first_key + col * stride + b, x, y, i, col, c)
        hits += hit
    return length, hits
