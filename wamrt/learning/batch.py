"""The task seen by the batched learners: DMP parameter vectors → rollouts → eq. 5 rewards, many at once.

A parameter vector θ (D = C·P) stacks the P DMP parameters of each of the task's C coordinates (x, y per arm, in
the task's arm order). Batches are columns: ``(D, M)`` (or blocks ``(n, D, K)``, column s·K + k) in, ``(M,)``
out. Rollouts use the linear map of :mod:`wamrt.learning.dmp` in a time-major ``(C, T, m)`` layout, one BLAS
matmul per coordinate and chunk with the unforced response folded in (a row of ones under θ and the response
as one more basis column), each arm's coordinates taken relative to its first bottle (which the bottle test
then need not subtract); the reward uses :func:`wamrt.learning.reward.terms_time_major`. Chunks of a few
hundred columns keep the scratch arrays in cache; every buffer is allocated once per call.

That numpy path is the reference. By default (``engine="auto"``, where numba imports) the same computation runs
as one compiled loop per column (:func:`_kernel_loop`): the rollout (each coordinate accumulated from the
unforced response over the parameters, in θ's precision), segment lengths, the nearest vertex per bottle and,
only for columns in the uncertain band, the exact segment test with the reference's float64 arithmetic — all
in L1 cache, with no numpy call per chunk. No fast-math: every value is computed in a fixed order, so the
numbers are the same on every machine; against the numpy path the rollouts differ by float rounding (BLAS
sums in another order), which can move a bottle test that sits within rounding of the clearance.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from wamrt.task import Task

from . import jit
from .dmp import DMP, RolloutMap, fit, resample, rollout, rollout_map
from .normals import standard_normal_f32
from .reward import MARGIN, Pending, scratch, terms_pending

DIMS = 2  # table-plane coordinates per arm
Engine = Literal["auto", "numba", "numpy"]


@dataclass(frozen=True, eq=False)
class TaskModel:
    """Per-coordinate starts and goals, per-arm bottles, and the rollout map in float64 and float32."""

    task: Task
    dmp: DMP
    rmap: RolloutMap
    starts: np.ndarray  # (C,)
    goals: np.ndarray  # (C,)
    bottles: tuple[np.ndarray, ...]  # per arm (B, 2)
    base: np.ndarray  # (C, T) unforced response per coordinate
    basis32: np.ndarray  # (T, P)
    base32: np.ndarray  # (C, T)
    origins: np.ndarray  # (C,) per coordinate: its arm's first bottle (0 for an arm without bottles)
    aug: np.ndarray  # (C, T, P + 1) basis with the unforced response relative to the origin as last column
    aug32: np.ndarray  # the same in float32
    aug_t: np.ndarray  # (C, P + 1, T) aug transposed (the compiled kernel's layout), float64
    aug_t32: np.ndarray  # the same in float32
    shifted: np.ndarray  # (A, B_max, 2) each arm's bottles relative to its first (padding 0)
    n_bottles: np.ndarray  # (A,) bottles per arm

    @property
    def n_coords(self) -> int:
        return len(self.starts)

    @property
    def n_params(self) -> int:
        return self.rmap.basis.shape[1]

    @property
    def dim(self) -> int:
        return self.n_coords * self.n_params


_BY_OBJECT: dict[tuple[int, DMP], tuple[Task, TaskModel]] = {}  # the last few tasks asked for, by identity


def task_model(task: Task, dmp: DMP | None = None) -> TaskModel:
    """The (cached) model of *task* with the DMP constants *dmp* (default :class:`DMP`).

    Looked up first by the Task object (a Task is frozen; the entry holds it, so its id is not reused), then by
    its repr, which takes about 0.4 ms: more than a small HGAL start costs."""
    dmp = dmp or DMP()
    key = (id(task), dmp)
    hit = _BY_OBJECT.get(key)
    if hit is None or hit[0] is not task:
        if len(_BY_OBJECT) >= 16:
            _BY_OBJECT.clear()
        hit = _BY_OBJECT[key] = (task, _task_model(repr(task), task, dmp))
    return hit[1]


@functools.lru_cache(maxsize=16)
def _cached(key: str, dmp: DMP) -> list[TaskModel]:
    return []


def _task_model(key: str, task: Task, dmp: DMP) -> TaskModel:
    slot = _cached(key, dmp)  # Task holds dicts (unhashable), so its repr is the key
    if not slot:
        slot.append(_build(task, dmp))
    return slot[0]


def _build(task: Task, dmp: DMP) -> TaskModel:
    rmap = rollout_map(dmp)
    starts = np.concatenate([np.asarray(a.start, dtype=float) for a in task.arms])
    goals = np.concatenate([np.asarray(a.end, dtype=float) for a in task.arms])
    base = goals[:, None] + (starts - goals)[:, None] * rmap.h
    for a in (starts, goals, base):
        a.flags.writeable = False
    bottles = tuple(a.bottle_xy for a in task.arms)
    basis32, base32 = rmap.basis.astype(np.float32), base.astype(np.float32)
    origins = np.concatenate([b[0] if len(b) else np.zeros(DIMS) for b in bottles])
    aug = np.concatenate(
        [np.broadcast_to(rmap.basis, (len(starts), *rmap.basis.shape)), (base - origins[:, None])[..., None]], axis=2
    )
    aug32 = aug.astype(np.float32)
    aug_t = np.ascontiguousarray(aug.transpose(0, 2, 1))
    aug_t32 = aug_t.astype(np.float32)
    n_bottles = np.array([len(b) for b in bottles], dtype=np.int64)
    shifted = np.zeros((len(bottles), max(1, int(n_bottles.max(initial=0))), DIMS))
    for i, b in enumerate(bottles):
        shifted[i, : len(b)] = b - origins[DIMS * i : DIMS * (i + 1)]
    for a in (origins, aug, aug32, aug_t, aug_t32, n_bottles, shifted):
        a.flags.writeable = False
    return TaskModel(
        task,
        dmp,
        rmap,
        starts,
        goals,
        bottles,
        base,
        basis32,
        base32,
        origins,
        aug,
        aug32,
        aug_t,
        aug_t32,
        shifted,
        n_bottles,
    )


def standard_normal(rng: np.random.Generator, shape: tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
    """Standard normal samples: float64 by numpy's sampler, float32 by the inverse normal CDF of one 32-bit
    uniform each (:func:`wamrt.learning.normals.standard_normal_f32`, compiled where numba runs, the same
    numbers either way)."""
    dtype = np.dtype(dtype)
    if dtype == np.float64:
        return rng.standard_normal(shape, dtype=np.float64)
    if dtype != np.float32:
        raise TypeError(f"Unsupported dtype {dtype!r} for standard_normal")  # as numpy's own sampler
    return standard_normal_f32(rng, shape)


def rollouts_time_major(model: TaskModel, theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Rollouts (C, T, m) of parameter columns θ (D, m): y_c = base_c + B θ_c (the linear map), in θ's dtype."""
    c, p = model.n_coords, model.n_params
    m = theta.shape[1]
    f32 = theta.dtype == np.float32
    basis = model.basis32 if f32 else model.rmap.basis
    base = model.base32 if f32 else model.base
    if out is None:
        out = np.empty((c, model.dmp.n_points, m), dtype=theta.dtype)
    for k in range(c):
        np.matmul(basis, theta[k * p : (k + 1) * p], out=out[k])
        out[k] += base[k][:, None]
    return out


CHUNK = 512  # columns per chunk: (C, T, chunk) rollouts and the reward's scratch stay in the L2 cache


def _column_pieces(shape: tuple[int, ...], chunk: int) -> list[tuple[int, int, int, int]]:
    """Chunks of the columns of θ (D, M) or (n, D, K) as (first sim, last sim + 1, first k, last k + 1): whole
    simulations per chunk where K fits in one, else pieces of one simulation's K."""
    if len(shape) == 2:
        return [(0, 1, m0, min(m0 + chunk, shape[1])) for m0 in range(0, shape[1], chunk)]
    n, _, k = shape
    if k >= chunk:
        return [(s, s + 1, k0, min(k0 + chunk, k)) for s in range(n) for k0 in range(0, k, chunk)]
    per = max(1, chunk // k)
    return [(s0, min(s0 + per, n), 0, k) for s0 in range(0, n, per)]


def evaluate_params(
    model: TaskModel, theta: np.ndarray, chunk: int = CHUNK, engine: Engine = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5 rewards and bottles knocked (scaled) of parameter columns θ (D, M) → (M,), (M,).

    θ may also be a block (n, D, K) of n simulations' K columns each (as :func:`wamrt.learning.al.al` samples
    them); its columns are then taken in the order s·K + k. float32 θ is evaluated in float32 (bottle hits
    exact for those float32 vertices, see :func:`~wamrt.learning.reward.terms_time_major`), else in float64.
    ``engine``: ``"numba"`` the compiled loop, ``"numpy"`` the reference path, ``"auto"`` numba where it
    imports.
    """
    task = model.task
    theta = np.asarray(theta)
    if theta.dtype not in (np.float32, np.float64):
        theta = theta.astype(np.float64)
    if engine != "numpy":
        kernel = _compiled()
        if kernel is not None:
            # columns as rows, copied: the kernel reads a row's parameters side by side (a transposed view
            # would put each of them on its own page, which costs a wide θ twice as much)
            rows = theta.T if theta.ndim == 2 else theta.transpose(0, 2, 1).reshape(-1, theta.shape[1])
            rows = np.ascontiguousarray(rows)
            return _evaluate_compiled(model, rows, kernel)
        if engine == "numba":
            raise RuntimeError("evaluate_params(engine='numba'): numba is not installed")
    dt = theta.dtype
    c, p, t = model.n_coords, model.n_params, model.dmp.n_points
    pieces = _column_pieces(theta.shape, chunk)
    m_total = theta.shape[1] if theta.ndim == 2 else theta.shape[0] * theta.shape[2]
    width = max((s1 - s0) * (k1 - k0) for s0, s1, k0, k1 in pieces) if pieces else 0
    aug = model.aug32 if dt == np.float32 else model.aug
    lhs = np.ones((c, p + 1, width), dtype=dt)  # θ per coordinate over a row of ones (the unforced response)
    coords = np.empty((c, t, width), dtype=dt)
    work = scratch(t, width, dt)
    shifted = [b - model.origins[DIMS * i : DIMS * (i + 1)] for i, b in enumerate(model.bottles)]
    n_keys = max(1, sum(len(b) for b in shifted))  # (column, bottle) keys of the pending exact tests
    first = np.cumsum([0] + [len(b) for b in shifted])
    pending = Pending()
    length = np.zeros(m_total)
    hits = np.zeros(m_total, dtype=np.int64)
    m0 = 0
    for s0, s1, k0, k1 in pieces:
        w = (s1 - s0) * (k1 - k0)
        rows = lhs[:, :p, :w]
        if theta.ndim == 2:
            rows[...] = theta[:, k0:k1].reshape(c, p, w)
        else:  # (n, D, K) → (C, P, n·K) without a separate transposed copy
            src = theta[s0:s1, :, k0:k1].reshape(s1 - s0, c, p, k1 - k0)
            rows.reshape(c, p, s1 - s0, k1 - k0)[...] = src.transpose(1, 2, 0, 3)
        out = coords[:, :, :w]
        for k in range(c):
            np.matmul(aug[k], lhs[k, :, :w], out=out[k])
        for i, bottles in enumerate(shifted):
            arm = out[DIMS * i : DIMS * (i + 1)]
            seg_len, seg_hits = terms_pending(
                arm, bottles, task.clearance, work, pending, m0 * n_keys + first[i], n_keys
            )
            length[m0 : m0 + w] += seg_len
            hits[m0 : m0 + w] += seg_hits
        m0 += w
    hits += pending.hits(task.clearance, m_total, n_keys)
    rewards = task.scale * (-task.alpha * length - hits)  # eq. 5, halved for the dual task
    knocked = task.scale * hits
    return rewards, knocked


# --- the compiled kernel (numba) --------------------------------------------------------------------------


def _exact_loop(x0, y0, x1, y1, cx, cy, clearance):
    """reward.polyline_distance's float64 arithmetic for one segment: inside the clearance?"""
    ax = float(x0)
    ay = float(y0)
    abx = float(x1) - ax
    aby = float(y1) - ay
    den = abx * abx + aby * aby
    if den < 2.2250738585072014e-308:  # np.maximum(den, tiny), NaN kept
        den = 2.2250738585072014e-308
    t = ((cx - ax) * abx + (cy - ay) * aby) / den
    if t < 0.0:  # np.clip, NaN kept
        t = 0.0
    elif t > 1.0:
        t = 1.0
    ex = ax + t * abx - cx
    ey = ay + t * aby - cy
    return np.sqrt(ex * ex + ey * ey) < clearance


def _rollout_loop(theta, j, aug_t, c, x):
    """Coordinate c of row j of θ (M, D) rolled out into x (T,): the unforced response (relative to the arm's
    first bottle) plus each parameter's response in turn, x_t = ((r_t + θ_0 b_0t) + θ_1 b_1t) + … (the linear
    map of :mod:`.dmp`), five parameters per pass over x: the sums of one pass per parameter, in the same order,
    with a fifth of the loads and stores."""
    p = aug_t.shape[1] - 1
    t_n = aug_t.shape[2]
    ft = aug_t.dtype.type
    for t in range(t_n):
        x[t] = aug_t[c, p, t]
    first = c * p
    q = 0
    while q + 5 <= p:
        w0 = ft(theta[j, first + q])
        w1 = ft(theta[j, first + q + 1])
        w2 = ft(theta[j, first + q + 2])
        w3 = ft(theta[j, first + q + 3])
        w4 = ft(theta[j, first + q + 4])
        for t in range(t_n):  # evaluated left to right: the order of five single passes
            x[t] = (
                x[t]
                + w0 * aug_t[c, q, t]
                + w1 * aug_t[c, q + 1, t]
                + w2 * aug_t[c, q + 2, t]
                + w3 * aug_t[c, q + 3, t]
                + w4 * aug_t[c, q + 4, t]
            )
        q += 5
    while q < p:
        w = ft(theta[j, first + q])
        for t in range(t_n):
            x[t] += w * aug_t[c, q, t]
        q += 1


def _pairwise_sum(buf):
    """The sum of buf (a power of two long, at least 8), pairwise by halving: buf[i] += buf[i + h] for
    h = n/2, n/4, …, 8 (elementwise passes, which vectorise), then the last eight in a fixed tree. The same
    order on every machine; buf[:n/2] is overwritten."""
    h = buf.shape[0] // 2
    while h >= 8:
        for i in range(h):
            buf[i] = buf[i] + buf[i + h]
        h //= 2
    return ((buf[0] + buf[4]) + (buf[2] + buf[6])) + ((buf[1] + buf[5]) + (buf[3] + buf[7]))


def _kernel_loop(theta, aug_t, shifted, n_bottles, clearance, sure2, widen, scratch, out_len, out_hits, out_bad):
    """Path length and bottles knocked of the rows of θ (M, D) (one parameter vector each) → out_*[j]; out_bad
    marks a column whose length is not finite (left to the numpy path). The bounds are terms_time_major's.

    ``scratch`` = (s2, s2 bits, d2, d2 bits, seg, one, one bits): squared segment lengths (T − 1,) and squared
    distances to a bottle (T,) with an integer view of each, the segment lengths zero-padded to a power of two,
    and one float with its integer view (bits back to a float). Squares are ≥ 0, and non-negative floats order
    as their bit patterns do, so their largest and smallest are integer max / min reductions (exact in any
    order, so they vectorise; a NaN makes the length NaN, and the column goes to the numpy path). The length
    is the pairwise sum of the segment lengths (:func:`_pairwise_sum`)."""
    s2, s2_bits, d2, d2_bits, seg, one, one_bits = scratch
    m_cols = theta.shape[0]
    n_coords, _, t_n = aug_t.shape
    ft = aug_t.dtype.type
    x = np.empty(t_n, aug_t.dtype)
    y = np.empty(t_n, aug_t.dtype)
    c2 = ft(clearance * clearance)
    for j in range(m_cols):
        total = 0.0
        hits = 0
        bad = False
        for a in range(n_coords // 2):
            _rollout_jit(theta, j, aug_t, 2 * a, x)
            _rollout_jit(theta, j, aug_t, 2 * a + 1, y)
            for t in range(t_n - 1):
                dx = x[t + 1] - x[t]
                dy = y[t + 1] - y[t]
                s2[t] = dx * dx + dy * dy
            for t in range(t_n - 1):  # on its own, so the square roots vectorise (seg's padding stays 0)
                seg[t] = np.sqrt(s2[t])
            longest_bits = s2_bits[0]
            for t in range(t_n - 1):
                v = s2_bits[t]
                longest_bits = v if v > longest_bits else longest_bits
            one_bits[0] = longest_bits
            longest2 = one[0]  # the float whose bits those are
            length = _pairwise_jit(seg)
            if not np.isfinite(length):
                bad = True
            total += np.float64(length)
            far2 = (c2 + ft(0.25) * longest2) * ft(widen)
            for b in range(n_bottles[a]):
                cx = shifted[a, b, 0]
                cy = shifted[a, b, 1]
                fx = ft(cx)
                fy = ft(cy)
                for t in range(t_n):
                    ex = x[t] - fx
                    ey = y[t] - fy
                    d2[t] = ex * ex + ey * ey
                near_bits = d2_bits[0]
                for t in range(t_n):
                    v = d2_bits[t]
                    near_bits = v if v < near_bits else near_bits
                one_bits[0] = near_bits
                near = one[0]
                if near < sure2:
                    hits += 1
                elif near < far2:  # only segments with an end inside the band can come within the clearance
                    for t in range(t_n - 1):
                        if (d2[t] < far2 or d2[t + 1] < far2) and _exact_jit(
                            x[t], y[t], x[t + 1], y[t + 1], cx, cy, clearance
                        ):
                            hits += 1
                            break
        out_len[j] = total
        out_hits[j] = hits
        out_bad[j] = bad


def _paths_loop(theta, aug_t, out):
    """The vertices _kernel_loop computes for the rows of θ (M, D), by the same function: out (M, C, T)."""
    for j in range(theta.shape[0]):
        for c in range(aug_t.shape[0]):
            _rollout_jit(theta, j, aug_t, c, out[j, c])


_exact_jit: Any = None
_rollout_jit: Any = None
_pairwise_jit: Any = None
_KERNEL: list[Any] = []


def _compiled() -> Any:
    """The compiled kernel (numba, cached on disk beside this module), or None where numba
    does not run (:mod:`.jit`)."""
    global _exact_jit, _rollout_jit, _pairwise_jit
    if not _KERNEL:
        if jit.numba_module() is None:
            _KERNEL.append(None)
        else:
            _exact_jit = jit.njit(_exact_loop)
            _rollout_jit = jit.njit(_rollout_loop)
            _pairwise_jit = jit.njit(_pairwise_sum)
            _KERNEL.extend([jit.njit(_kernel_loop), jit.njit(_paths_loop)])
    return _KERNEL[0]


def kernel_paths(model: TaskModel, rows: np.ndarray) -> np.ndarray:
    """The vertices the compiled kernel tests for parameter rows θ (M, D): (M, C, T) in θ's precision, each arm's
    coordinates relative to its first bottle (``model.origins``; the bottles then are ``model.shifted``)."""
    if _compiled() is None:
        raise RuntimeError("kernel_paths: numba is not installed")
    rows = np.ascontiguousarray(rows)
    aug_t = model.aug_t32 if rows.dtype == np.float32 else model.aug_t
    out = np.empty((rows.shape[0], model.n_coords, model.dmp.n_points), dtype=aug_t.dtype)
    _KERNEL[1](rows, aug_t, out)
    return out


def evaluate_rows(model: TaskModel, rows: np.ndarray, engine: Engine = "auto") -> tuple[np.ndarray, np.ndarray]:
    """:func:`evaluate_params` for parameter vectors as rows, θ (M, D) → (M,), (M,) (the compiled kernel's own
    layout: no transposed copy)."""
    rows = np.asarray(rows)
    if rows.dtype not in (np.float32, np.float64):
        rows = rows.astype(np.float64)
    kernel = _compiled() if engine != "numpy" else None
    if kernel is None:
        if engine == "numba":
            raise RuntimeError("evaluate_rows(engine='numba'): numba is not installed")
        return evaluate_params(model, rows.T, engine="numpy")
    return _evaluate_compiled(model, rows, kernel)


def _evaluate_compiled(model: TaskModel, rows: np.ndarray, kernel: Any) -> tuple[np.ndarray, np.ndarray]:
    task = model.task
    dt = rows.dtype
    m = rows.shape[0]
    length, hits, bad = np.empty(m), np.empty(m, dtype=np.int64), np.empty(m, dtype=bool)
    margin = MARGIN[np.dtype(dt)]
    c2 = task.clearance * task.clearance
    aug_t = model.aug_t32 if dt == np.float32 else model.aug_t
    sure2 = dt.type(c2 * (1.0 - 2.0 * margin))
    t_n = model.dmp.n_points
    ints = np.int32 if dt == np.float32 else np.int64
    s2, d2 = np.empty(t_n - 1, dtype=dt), np.empty(t_n, dtype=dt)
    seg = np.zeros(max(8, 1 << max(0, t_n - 2).bit_length()), dtype=dt)  # a power of two ≥ T − 1
    one = np.empty(1, dtype=dt)
    scratch = (s2, s2.view(ints), d2, d2.view(ints), seg, one, one.view(ints))
    widen = 1.0 + 2.0 * margin
    kernel(rows, aug_t, model.shifted, model.n_bottles, task.clearance, sure2, widen, scratch, length, hits, bad)
    rewards, knocked = task.scale * (-task.alpha * length - hits), task.scale * hits
    if bad.any():  # non-finite paths: the reference semantics of the numpy path
        rewards[bad], knocked[bad] = evaluate_params(model, rows[bad].T, engine="numpy")
    return rewards, knocked


def warm_up() -> bool:
    """Compile (or load from numba's cache) the kernel for float32 and float64 now; True where numba is there."""
    if _compiled() is None:
        return False
    from wamrt.task import SINGLE

    model = task_model(SINGLE)
    for dtype in (np.float32, np.float64):  # rows (C order: AL's samples) and columns (their transposed view)
        columns = np.repeat(initial_mean(model)[:, None], 2, axis=1).astype(dtype)
        evaluate_params(model, columns, engine="numba")
        evaluate_rows(model, columns.T.copy(), engine="numba")
    return True


def trajectories(model: TaskModel, theta: np.ndarray) -> dict[str, np.ndarray]:
    """Rollouts per arm (..., T, 2) of parameter vectors θ (..., D), in float64 via :func:`dmp.rollout`."""
    theta = np.asarray(theta, dtype=float)
    per_coord = theta.reshape(*theta.shape[:-1], model.n_coords, model.n_params)
    ys = rollout(model.rmap, model.starts, model.goals, per_coord)  # (..., T, C)
    return {a.arm: ys[..., DIMS * i : DIMS * (i + 1)] for i, a in enumerate(model.task.arms)}


def params_of(model: TaskModel, paths: dict[str, np.ndarray]) -> np.ndarray:
    """Parameter vector (D,) fitted to one trajectory per arm (N_a, 2) (resampled in time to the DMP's points),
    with the task's starts and goals."""
    parts = []
    for i, a in enumerate(model.task.arms):
        traj = resample(np.asarray(paths[a.arm], dtype=float)[:, :DIMS], model.dmp.n_points)
        sl = slice(DIMS * i, DIMS * (i + 1))
        parts.append(fit(model.rmap, traj, model.starts[sl], model.goals[sl]).reshape(-1))
    return np.concatenate(parts)


def min_jerk_line(start: ArrayLike, end: ArrayLike, n: int) -> np.ndarray:
    """Straight line from start to end with minimum-jerk timing, n points."""
    s = np.linspace(0.0, 1.0, n)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return np.asarray(start, dtype=float) + s[:, None] * (np.asarray(end, dtype=float) - np.asarray(start, dtype=float))


def initial_mean(model: TaskModel) -> np.ndarray:
    """AL's initial policy mean: the DMP fitted to each arm's straight line (minimum-jerk timing)."""
    n = model.dmp.n_points
    return params_of(model, {a.arm: min_jerk_line(a.start, a.end, n) for a in model.task.arms})
