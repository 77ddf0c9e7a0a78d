"""Time alignment of trajectory segments to a reference (the paper's Appendix A).

1. Normalisation to the reference (eq. 6), one of two (``normalisation``):
   ``"isotropic"`` (wamrt's default): every curve is centred on the reference's mean and divided by the
   reference's spread (one scale for every coordinate, so the geometry is kept; :func:`normalise`);
   ``"paper"``: eq. 6 as printed, per coordinate each curve's range rescaled to the reference's range keeping its
   own minimum, then divided by the reference's range (:func:`normalise_paper`, zero ranges as documented there
   and in docs/learning.md §4.2). Either way the cost below does not depend on units.
2. Each curve becomes a cubic spline c_k(t) over normalised time t ∈ [0, 1] (not-a-knot, as scipy's
   ``CubicSpline``; all curves' splines from one banded solve, :func:`splines`).
3. Each curve gets a time warp τ_k(t) whose derivative is a weighted sum of J = 10 equally spaced Gaussians
   (eq. 7), τ'(t) = Σ_j a_j φ_j(t) / Σ_j a_j Φ_j(1), τ(t) = Σ_j a_j Φ_j(t) / Σ_j a_j Φ_j(1) with Φ_j(t) = ∫_0^t φ_j,
   so τ(0) = 0 and τ(1) = 1 for any a.
4. Cost (eq. 8): C(a) = mean_t ‖c_k(τ(t)) − c_ref(t)‖² + λ · mean_t min(0, τ'(t))², the second term penalising a
   non-monotone warp.
5. Gradient descent with the adaptive step: rate 0.1 at first, ×1.05 after a step that lowers C, ×0.8 (and the
   step undone) after one that does not. All curves are optimised together, each with its own rate. The
   overlapping Gaussians make C badly conditioned in a (plain descent needs thousands of steps), so by default
   the gradient is multiplied by a fixed metric, the pseudo-inverse of the Gram matrix of ∂τ/∂a at the identity
   warp; ``precondition=False`` gives the plain rule. A curve stops when a step that lowers C no longer lowers
   it by ``tol`` (relative), or when the first-order decrease of a unit step, gᵀPg, falls below ``gtol``·C (a
   stationary point; P the metric), or after ``max_iter`` trials; stopped curves are no longer evaluated.
6. The warped splines are resampled at a common number of points.

The cost is evaluated on the splines themselves (their piecewise cubic coefficients at the warped times), with
the warp's two time bases in one matrix product and the gradient's in another.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypedDict

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg.lapack import dgtsv as _gtsv
from scipy.special import erf

from . import jit

N_GAUSSIANS = 10
FLAT = 1e-12  # m: a coordinate whose range (max − min) is at most this is constant (eq. 6's zero-range cases)

Normalisation = Literal["isotropic", "paper"]
NORMALISATIONS: tuple[Normalisation, ...] = ("isotropic", "paper")
Engine = Literal["auto", "numba", "numpy"]


class AlignOptions(TypedDict, total=False):
    """The keyword options of :func:`align` (a caller passing them through, e.g. :func:`~wamrt.learning.hgl.hgl`)."""

    n_gaussians: int
    n_eval: int
    penalty: float
    rate: float
    grow: float
    shrink: float
    max_iter: int
    tol: float
    gtol: float
    precondition: bool
    normalisation: Normalisation
    engine: Engine


@dataclass(frozen=True)
class Alignment:
    """Aligned curves (K, n_out, d), their warps τ_k at the output times (K, n_out), costs before/after (K,)."""

    aligned: np.ndarray
    warps: np.ndarray
    times: np.ndarray
    cost_before: np.ndarray
    cost_after: np.ndarray
    params: np.ndarray  # (K, J) Gaussian weights a
    iterations: int


def reference_frame(reference: np.ndarray) -> tuple[np.ndarray, float]:
    """The reference's mean point and spread (RMS distance of its points from the mean; 1 if it is a point)."""
    ref = np.asarray(reference, dtype=float)
    mean = ref.mean(axis=0)
    spread = float(np.sqrt(((ref - mean) ** 2).sum(axis=1).mean()))
    return mean, (spread if spread > 0 else 1.0)


def normalise(curve: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Eq. 6, wamrt's isotropic form: (c − mean(ref)) / spread(ref)."""
    mean, spread = reference_frame(reference)
    return (np.asarray(curve, dtype=float) - mean) / spread


def paper_affine(curve: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 6 as printed, as the per-coordinate affine map p̂(j) = scale(j)·p(j) + offset(j) of *curve* (N_k, d).

    Per coordinate j, with m_k, r_k the curve's minimum and range (max − min) and m_1, r_1 the reference's:

        p̂ = ((p − m_k)·r_1/r_k + m_k) / r_1 = (p − m_k)/r_k + m_k/r_1

    so every curve spans [m_k/r_1, m_k/r_1 + 1] in j (the reference: [m_1/r_1, m_1/r_1 + 1]). Zero ranges
    (at most :data:`FLAT`), where eq. 6 divides by zero:

    - the reference constant in j (r_1 = 0): j carries no shape to align to; it is set to 0 for every curve
      (scale 0, offset 0), i.e. dropped from the alignment cost;
    - the curve constant in j (r_k = 0, r_1 > 0): it has no range to stretch; the stretched term
      (p − m_k)·r_1/r_k is taken as 0 (its limit as the curve flattens), leaving p̂ = m_k/r_1 (scale 0).
    """
    c, ref = np.asarray(curve, dtype=float), np.asarray(reference, dtype=float)
    return _paper_maps(c.min(axis=0), np.ptp(c, axis=0), np.ptp(ref, axis=0))


def _paper_maps(m_k: np.ndarray, r_k: np.ndarray, r_1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`paper_affine` from the curves' minima m_k and ranges r_k (..., d) and the reference's ranges r_1
    (d,): any number of curves at once, element by element the same operations."""
    ref_flat, flat = r_1 <= FLAT, r_k <= FLAT
    scale = np.where(ref_flat | flat, 0.0, 1.0 / np.where(flat, 1.0, r_k))
    offset = np.where(ref_flat, 0.0, m_k / np.where(ref_flat, 1.0, r_1) - scale * m_k)
    return scale, offset


def normalise_paper(curve: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Eq. 6 as printed (docs/learning.md §4.2): per coordinate, *curve*'s range stretched to the reference's
    keeping its own minimum, then divided by the reference's range; zero ranges as in :func:`paper_affine`."""
    scale, offset = paper_affine(curve, reference)
    return np.asarray(curve, dtype=float) * scale + offset


def affine(
    curve: np.ndarray, reference: np.ndarray, normalisation: Normalisation = "isotropic"
) -> tuple[np.ndarray, np.ndarray]:
    """(scale (d,), offset (d,)) of eq. 6 in the chosen form: p̂ = scale·p + offset."""
    if normalisation == "paper":
        return paper_affine(curve, reference)
    if normalisation != "isotropic":
        raise ValueError(f"unknown normalisation {normalisation!r} (known: {', '.join(NORMALISATIONS)})")
    mean, spread = reference_frame(reference)
    d = np.shape(reference)[-1]
    return np.full(d, 1.0 / spread), -mean / spread


def warp_basis(t: np.ndarray, n: int = N_GAUSSIANS, width: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussians φ_j(t) (len(t), n), their integrals Φ_j(t) = ∫_0^t φ_j (closed form by erf), and Φ_j(1) (n,).

    Centres equally spaced on [0, 1], standard deviation = the spacing.
    """
    t = np.asarray(t, dtype=float)
    c = np.linspace(0.0, 1.0, n)
    s = width / (n - 1)
    phi = np.exp(-0.5 * ((t[:, None] - c) / s) ** 2)
    k = s * np.sqrt(np.pi / 2.0)

    def integral(u: np.ndarray) -> np.ndarray:
        return k * (erf((u[:, None] - c) / (s * np.sqrt(2.0))) - erf(-c / (s * np.sqrt(2.0))))

    return phi, integral(t), integral(np.ones(1))[0]


def identity_params(n: int = N_GAUSSIANS) -> np.ndarray:
    """Gaussian weights whose warp is (nearly) the identity: least squares of Σ a_j φ_j(t) = 1."""
    return _identity_params(n).copy()


@functools.lru_cache(maxsize=16)
def _identity_params(n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, 201)
    phi, _, _ = warp_basis(t, n)
    a = np.linalg.lstsq(phi, np.ones_like(t), rcond=None)[0]
    a.flags.writeable = False
    return a


@functools.lru_cache(maxsize=256)
def _grid_basis(n_points: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The grid t = linspace(0, 1, n_points) and :func:`warp_basis` on it (φ, Φ, Φ(1)), made once (read-only)."""
    t = np.linspace(0.0, 1.0, n_points)
    out = (t, *warp_basis(t, n))
    for x in out:
        x.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class _Descent:
    """The constants of :func:`align`'s cost for (n_eval, n_gaussians): the grid, the warp's bases, the identity
    warp's weights and the preconditioner. Kept writeable (the compiled descent takes writeable arrays) and
    private: nothing writes them."""

    t: np.ndarray  # (n,) evaluation times
    total: np.ndarray  # (J,) Φ_j(1)
    basis_t: np.ndarray  # (J, 2n): τ·norm | τ'·norm
    basis_g: np.ndarray  # (2n, J)
    start: np.ndarray  # (J,) the identity warp's weights
    pre: np.ndarray  # (J, J) the metric: pinv of the Gram matrix of ∂τ/∂a at the identity warp


@functools.lru_cache(maxsize=16)
def _descent(n_eval: int, n_gaussians: int) -> _Descent:
    t = np.linspace(0.0, 1.0, n_eval)
    phi, big_phi, total = warp_basis(t, n_gaussians)
    basis_t = np.ascontiguousarray(np.concatenate([big_phi, phi], axis=0).T)  # (J, 2n): τ·norm | τ'·norm
    basis_g = np.ascontiguousarray(basis_t.T)  # (2n, J)
    a = _identity_params(n_gaussians)
    jac = (big_phi - t[:, None] * total) / (a @ total)
    pre = np.linalg.pinv(jac.T @ jac / n_eval, rcond=1e-4)
    return _Descent(t, total, basis_t, basis_g, np.array(a), pre)


def warp(a: np.ndarray, t: np.ndarray, n: int = N_GAUSSIANS) -> tuple[np.ndarray, np.ndarray]:
    """τ(t) and τ'(t) (eq. 7) for Gaussian weights a (..., n) at times t: each (..., len(t))."""
    phi, big_phi, total = warp_basis(t, n)
    a = np.asarray(a, dtype=float)
    norm = a @ total
    return (a @ big_phi.T) / norm[..., None], (a @ phi.T) / norm[..., None]


@dataclass(frozen=True, eq=False)
class Splines:
    """Cubic splines of curves over t ∈ [0, 1] (uniform knots), as local Hermite coefficients.

    Curve k's interval i (of ``segments[k]``) is row ``offsets[k] + i`` of ``coef`` (rows, 4, d): with v ∈ [0, 1]
    the position in the interval, c(t) = a0 + v·(a1 + v·(a2 + v·a3)) and c'(t) = (a1 + v·(2a2 + 3v·a3))·segments.
    :func:`splines` makes ``coef`` a view of a (4, d, rows) array (:attr:`coef_t`): the layout of the sums over
    points.
    """

    coef: np.ndarray
    offsets: np.ndarray  # (K,) first row of each curve
    segments: np.ndarray  # (K,) intervals per curve (points − 1)

    def rows(self, tau: np.ndarray, which: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Coefficient rows (K', n) and positions v (K', n) at times tau (K', n) of curves *which* (default all)."""
        seg = self.segments if which is None else self.segments[which]
        off = self.offsets if which is None else self.offsets[which]
        pos = np.clip(tau, 0.0, 1.0) * seg[:, None]
        i = np.minimum(pos.astype(np.int64), (seg - 1)[:, None])
        return i + off[:, None], pos - i

    @property
    def coef_t(self) -> np.ndarray:
        """``coef`` as (4, d, rows)."""
        return self.coef.transpose(1, 2, 0)

    def __call__(self, tau: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
        """Positions (K', n, d) at times tau (K', n)."""
        idx, v = self.rows(tau, which)
        ct = self.coef_t
        c = np.take(ct.reshape(-1, ct.shape[2]), idx, axis=1).reshape(*ct.shape[:2], *idx.shape)  # (4, d, K', n)
        at = c[0] + v * (c[1] + v * (c[2] + v * c[3]))  # (d, K', n)
        return np.ascontiguousarray(np.moveaxis(at, 0, -1))


def splines(curves: Sequence[np.ndarray]) -> Splines:
    """The not-a-knot cubic splines of *curves* (N_k, d) over uniform knots on [0, 1], as scipy's
    ``CubicSpline(np.linspace(0, 1, N_k), c)`` (to rounding), all of at least 4 points in one banded solve of the
    slopes (the blocks of a block-diagonal tridiagonal system); curves of 2 or 3 points through ``CubicSpline``."""
    curves = [np.asarray(c, dtype=float) for c in curves]
    d = curves[0].shape[1]
    n = np.array([len(c) for c in curves])
    seg = n - 1
    offsets = np.concatenate([[0], np.cumsum(seg)[:-1]])
    coef_t = np.empty((4, d, int(seg.sum())))
    coef = coef_t.transpose(2, 0, 1)  # (rows, 4, d)
    big = np.flatnonzero(n >= 4)
    if big.size:
        every = big.size == len(curves)
        y = np.concatenate([c.T for c in (curves if every else [curves[k] for k in big])], axis=1)  # (d, S)
        ns = n[big]
        starts = np.concatenate([[0], np.cumsum(ns)[:-1]])
        ends = starts + ns - 1
        # per interval of the points (S − 1 of them, one from each block's end to the next's start, ignored):
        # 1/h and the slope m; each value below is computed for every interval, then the blocks' own are kept
        within = np.ones(y.shape[1] - 1, dtype=bool)
        within[ends[:-1]] = False
        h_inv = np.ones(y.shape[1] - 1)
        h_inv[within] = np.repeat((ns - 1).astype(float), ns - 1)
        m = np.diff(y, axis=1) * h_inv  # (d, S − 1)
        # the slope system in scipy's form divided by h: s_{i−1} + 4 s_i + s_{i+1} = 3 (m_{i−1} + m_i), and the
        # not-a-knot ends s_0 + 2 s_1 = (5 m_0 + m_1)/2, 2 s_{N−2} + s_{N−1} = (m_{N−3} + 5 m_{N−2})/2; solved as
        # scipy's solve_banded((1, 1), ...) does: LAPACK's gtsv on the three diagonals
        size = y.shape[1]
        du, diag, dl = np.ones(size - 1), np.full(size, 4.0), np.ones(size - 1)  # row j: s_{j+1}, s_j, s_{j−1}
        diag[starts], diag[ends] = 1.0, 1.0
        du[starts], dl[ends - 1] = 2.0, 2.0
        du[ends[:-1]] = 0.0  # no coupling across blocks
        dl[ends[:-1]] = 0.0
        rhs = np.empty_like(y)
        rhs[:, 1:-1] = 3.0 * (m[:, :-1] + m[:, 1:])  # the interior rows (the blocks' first and last are set next)
        rhs[:, starts] = 0.5 * (5.0 * m[:, starts] + m[:, starts + 1])
        rhs[:, ends] = 0.5 * (m[:, ends - 2] + 5.0 * m[:, ends - 1])
        *_, slopes, info = _gtsv(dl, diag, du, rhs.T, 1, 1, 1, 1)  # (S, d), in rhs's memory
        if info != 0:
            raise np.linalg.LinAlgError("singular spline system")
        # Hermite form per interval in the local variable v = (t − t_i)/h: a1 = h s_i, a2 = h (3m − 2s_i − s_{i+1}),
        # a3 = h (s_i + s_{i+1} − 2m)
        h = 1.0 / h_inv
        s0, s1 = slopes.T[:, :-1], slopes.T[:, 1:]
        pieces = np.stack([y[:, :-1], h * s0, h * (3.0 * m - 2.0 * s0 - s1), h * (s0 + s1 - 2.0 * m)])
        if every:
            np.compress(within, pieces, axis=2, out=coef_t)
        else:
            rows = np.concatenate([np.arange(offsets[k], offsets[k] + seg[k]) for k in big])
            coef_t[:, :, rows] = pieces[:, :, within]
    for k in np.flatnonzero(n < 4):  # 2 points: the line; 3: the parabola (CubicSpline's not-a-knot cases)
        if n[k] < 2:
            raise ValueError("a curve to align needs at least 2 points")
        pp = CubicSpline(np.linspace(0.0, 1.0, n[k]), curves[k], axis=0)
        h = 1.0 / seg[k]
        c = pp.c  # (4, N − 1, d), powers 3..0 of (t − t_i)
        piece = slice(offsets[k], offsets[k] + seg[k])
        coef[piece, 0], coef[piece, 1] = c[3], c[2] * h
        coef[piece, 2], coef[piece, 3] = c[1] * h**2, c[0] * h**3
    return Splines(coef, offsets, seg)


def align(
    curves: Sequence[np.ndarray],
    reference: int | np.ndarray = 0,
    n_out: int | None = None,
    *,
    n_gaussians: int = N_GAUSSIANS,
    n_eval: int = 200,
    penalty: float = 100.0,
    rate: float = 0.1,
    grow: float = 1.05,
    shrink: float = 0.8,
    max_iter: int = 300,
    tol: float = 1e-10,
    gtol: float = 1e-6,
    precondition: bool = True,
    normalisation: Normalisation = "isotropic",
    engine: Engine = "auto",
    known: np.ndarray | None = None,
) -> Alignment:
    """Align every curve (N_k, d) in time to the reference (an index into *curves*, or its own (N, d) curve).

    Returns the curves resampled at ``n_out`` points (default: the reference's length) after warping, in their
    own units (the normalisation, eq. 6 in the form ``normalisation``, only shapes the cost). A curve that is
    the reference (same index) keeps the identity warp.

    ``engine``: the descent as compiled loops (``"numba"``, one curve after another, each to its own stop) or as
    numpy arrays over all curves at once (``"numpy"``, the reference the compiled one is checked against); the
    same rule, the same stops, costs and gradients to rounding. ``"auto"``: numba where it imports.

    ``known`` (K, J): Gaussian weights an earlier call found for some of the curves (the rest NaN rows). A
    curve's descent depends only on that curve, the reference and the options, not on the other curves (bit for
    bit in the compiled descent; to rounding in the numpy one, whose products over all curves round by their
    shape: tested), so a row given for the same curve, reference and options is what the descent would find
    again; those curves are not descended (their ``cost_before`` is then the cost at the given weights, and
    ``iterations`` counts the others only).
    """
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"unknown normalisation {normalisation!r} (known: {', '.join(NORMALISATIONS)})")
    curves = [np.asarray(c, dtype=float) for c in curves]
    ref_idx = reference if isinstance(reference, int | np.integer) else None
    ref = curves[ref_idx] if ref_idx is not None else np.asarray(reference, dtype=float)
    n_out = len(ref) if n_out is None else n_out
    k = len(curves)
    spl = splines(curves if ref_idx is not None else [*curves, ref])
    const = _descent(n_eval, n_gaussians)
    t = const.t
    # eq. 6 as an affine map per curve (K, d), applied to the spline coefficients (the spline of the mapped points)
    if normalisation == "isotropic":  # one centre and scale for every curve
        mean, spread = reference_frame(ref)
        maps = np.full((k, ref.shape[1]), 1.0 / spread), np.broadcast_to(-mean / spread, (k, ref.shape[1]))
        ref_map = maps[0][0], maps[1][0]
    else:  # eq. 6 as printed: each curve's own per-coordinate map, from its points (step 2), all at once
        starts = np.concatenate([[0], np.cumsum([len(c) for c in curves])[:-1]])
        points = np.concatenate(curves)
        low = np.minimum.reduceat(points, starts, axis=0)  # each curve's minimum and range (np.ptp) per coordinate
        spans = np.maximum.reduceat(points, starts, axis=0) - low
        r_1 = np.ptp(ref, axis=0)
        maps = _paper_maps(low, spans, r_1)
        ref_map = _paper_maps(ref.min(axis=0), r_1, r_1)
    rows = int(spl.segments[:k].sum())
    coef_t = spl.coef_t[:, :, :rows] * np.repeat(maps[0].T, spl.segments[:k], axis=1)  # (4, d, rows of curves)
    coef_t[0] += np.repeat(maps[1].T, spl.segments[:k], axis=1)
    d = coef_t.shape[1]
    coef_t = coef_t.reshape(4 * d, rows)  # (component, row): gathers
    which_ref = np.array([ref_idx if ref_idx is not None else k])
    target = (spl(t[None], which_ref)[0] * ref_map[0] + ref_map[1]).T[:, None, :]  # (d, 1, n)
    seg_f = spl.segments[:k].astype(float)
    last = spl.segments[:k] - 1
    offsets = spl.offsets[:k]
    total, basis_t, basis_g = const.total, const.basis_t, const.basis_g  # eq. 7's bases (J, 2n), (2n, J)

    def cost_grad(a: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 8 and its gradient for the curves *idx* with Gaussian weights a (len(idx), J)."""
        norm = a @ total  # (K',)
        both = (a @ basis_t) / norm[:, None]  # eq. 7: τ (integrated) | τ'
        tau, dtau = both[:, :n_eval], both[:, n_eval:]
        seg = seg_f[idx][:, None]
        pos = np.clip(tau, 0.0, 1.0) * seg
        i = np.minimum(pos.astype(np.int64), last[idx][:, None])
        v = pos - i
        i += offsets[idx][:, None]
        c = np.take(coef_t, i, axis=1).reshape(4, d, *i.shape)  # the spline pieces at τ: (4, d, K', n)
        resid = c[0] + v * (c[1] + v * (c[2] + v * c[3])) - target  # c_k(τ) − c_ref(t), (d, K', n)
        slope = c[1] + v * (2.0 * c[2] + (3.0 * v) * c[3])  # c_k'(τ) / segments
        neg = np.minimum(dtau, 0.0)
        cost = ((resid * resid).sum(axis=(0, 2)) + penalty * (neg * neg).sum(axis=1)) / n_eval  # eq. 8
        weights = np.empty_like(both)  # ∂C/∂τ | ∂C/∂τ'
        np.multiply((resid * slope).sum(axis=0), seg * (2.0 / n_eval), out=weights[:, :n_eval])
        np.multiply(neg, 2.0 * penalty / n_eval, out=weights[:, n_eval:])
        # ∂τ/∂a_j = (Φ_j(t) − τ Φ_j(1)) / norm;  ∂τ'/∂a_j = (φ_j(t) − τ' Φ_j(1)) / norm
        grad = (weights @ basis_g - (weights * both).sum(axis=1)[:, None] * total) / norm[:, None]
        return cost, grad

    a = np.tile(const.start, (k, 1))
    pre = const.pre if precondition else np.eye(n_gaussians)  # pinv of the Gram matrix of ∂τ/∂a at the identity
    frozen = np.zeros(k, dtype=bool)
    if known is not None:
        known = np.asarray(known, dtype=float)
        if known.shape != a.shape:
            raise ValueError(f"align: known weights of shape {known.shape}, expected {a.shape}")
        given = np.isfinite(known).all(axis=1)
        a[given] = known[given]
        frozen |= given
    if ref_idx is not None:
        frozen[ref_idx] = True
    everyone = np.arange(k)
    descend = _compiled() if engine in ("auto", "numba") else None
    if engine == "numba" and descend is None:
        raise RuntimeError("align(engine='numba'): numba is not installed")
    if descend is not None:
        rows_coef = np.ascontiguousarray(coef_t.T)  # (rows, 4·d): a point's pieces in one cache line
        consts = (rows_coef, offsets, spl.segments[:k].astype(np.int64), np.ascontiguousarray(target[:, 0, :]))
        cost_before, cost, last = descend(
            a, frozen, *consts, basis_t, basis_g, total, pre, rate, grow, shrink, max_iter, tol, gtol, penalty
        )
        it = min(int(last) + 1, max_iter) if max_iter > 0 else 0
    else:
        cost, grad = cost_grad(a, everyone)
        cost_before = cost.copy()
        lr = np.full(k, rate)
        it = 0
        for it in range(1, max_iter + 1):  # noqa: B007 - the count is reported
            idx = np.flatnonzero(~frozen & (lr > 1e-9))
            if not idx.size:
                break
            step = grad[idx] @ pre
            trial = a[idx] - lr[idx, None] * step
            new_cost, new_grad = cost_grad(trial, idx)
            old = cost[idx]
            better = new_cost < old
            small = better & (old - new_cost < tol * np.maximum(old, 1e-12))
            won = idx[better]
            a[won], grad[won], cost[won] = trial[better], new_grad[better], new_cost[better]
            lr[idx] = np.where(better, lr[idx] * grow, lr[idx] * shrink)
            # a stationary point: the first-order decrease of a unit step along −P·g is negligible
            flat = better & ((new_grad * (new_grad @ pre)).sum(axis=1) < gtol * np.maximum(new_cost, 1e-300))
            frozen[idx[small | flat]] = True
    times, _, big_phi_out, total_out = _grid_basis(n_out, n_gaussians)
    tau_out = np.clip((a @ big_phi_out.T) / (a @ total_out)[:, None], 0.0, 1.0)  # eq. 7: τ at the output times
    if ref_idx is not None:
        tau_out[ref_idx] = times
    aligned = spl(tau_out, everyone)
    return Alignment(aligned, tau_out, times.copy(), cost_before, cost, a, it)


# --- the descent as compiled loops (numba) ----------------------------------------------------------------------
# The same cost, gradient and rule as align's numpy loop, one curve at a time (the curves do not interact), in
# float64 without fast-math: a fixed order of operations, so the same bits on every machine. The loops below do
# exactly the floating-point operations of the plain loops (one Gaussian, one point, one coordinate at a time), in
# the same order, only arranged for speed: a sum x + a·b + c·d + … is evaluated left to right, which is the same as
# adding its terms one by one; a term that is exactly zero is skipped only where adding it could at most turn a
# zero's sign, which nothing downstream can see (see _cost_loop); and the gradient is computed only for the
# trials that are accepted (a rejected trial's gradient was never used).


def _cost_loop(a, seg, off, coef, target, big_phi, phi, total, penalty, tau, dtau, pos, rows, res, kept):
    """Eq. 8 for one curve with Gaussian weights a (J,) → (cost, norm = Σ_j a_j Φ_j(1), m).

    coef: the spline rows (rows, 4·d), a point's pieces side by side; big_phi, phi: Φ_j, φ_j at the n times (J, n).
    Leaves in the scratch arrays (n,) what :func:`_grad_loop` needs: τ (tau), the position v ∈ [0, 1] of τ in its
    spline piece and that piece's row (pos, rows), the residuals c_k(τ) − c_ref(t) per coordinate (res, (d, n)),
    and in kept[:m] the points whose penalty term is not exactly zero (their τ' in dtau).
    """
    n_basis, n = big_phi.shape
    d = target.shape[0]
    norm = 0.0
    for j in range(n_basis):
        norm += a[j] * total[j]
    # eq. 7 times norm: τ·norm = Σ_j a_j Φ_j(t) (tau), τ'·norm = Σ_j a_j φ_j(t) (dtau), summed j = 0, 1, … from
    # 0.0; five Gaussians a pass (tau and dtau loaded and stored once per five terms), then one at a time
    j = 0
    if n_basis >= 5:
        a0, a1, a2, a3, a4 = a[0], a[1], a[2], a[3], a[4]
        for q in range(n):
            tau[q] = (
                0.0
                + a0 * big_phi[0, q]
                + a1 * big_phi[1, q]
                + a2 * big_phi[2, q]
                + a3 * big_phi[3, q]
                + a4 * big_phi[4, q]
            )
            dtau[q] = 0.0 + a0 * phi[0, q] + a1 * phi[1, q] + a2 * phi[2, q] + a3 * phi[3, q] + a4 * phi[4, q]
        j = 5
    else:
        for q in range(n):
            tau[q] = 0.0
            dtau[q] = 0.0
    while j + 5 <= n_basis:
        a0, a1, a2, a3, a4 = a[j], a[j + 1], a[j + 2], a[j + 3], a[j + 4]
        for q in range(n):
            tau[q] = (
                tau[q]
                + a0 * big_phi[j, q]
                + a1 * big_phi[j + 1, q]
                + a2 * big_phi[j + 2, q]
                + a3 * big_phi[j + 3, q]
                + a4 * big_phi[j + 4, q]
            )
            dtau[q] = (
                dtau[q]
                + a0 * phi[j, q]
                + a1 * phi[j + 1, q]
                + a2 * phi[j + 2, q]
                + a3 * phi[j + 3, q]
                + a4 * phi[j + 4, q]
            )
        j += 5
    while j < n_basis:
        aj = a[j]
        for q in range(n):
            tau[q] = tau[q] + aj * big_phi[j, q]
            dtau[q] = dtau[q] + aj * phi[j, q]
        j += 1
    # τ, and where it falls on the spline: piece (row) and position v in it; int32 so that the loop vectorises
    # (the same integer as int64: a curve has far fewer than 2³¹ points)
    segf = float(seg)
    top = np.int32(seg - 1)
    for q in range(n):
        x = tau[q] / norm
        tau[q] = x
        x = 0.0 if not x > 0.0 else (1.0 if x > 1.0 else x)  # clip (and NaN → 0)
        x *= segf
        i = np.int32(x)
        if i > top:
            i = top
        pos[q] = x - i
        rows[q] = off + i
    # the fit term: residuals r = c_k(τ) − c_ref(t) and Σ r², point by point, coordinate by coordinate (d = 2,
    # the planar tasks, written out: the same operations as the general loop)
    fit = 0.0
    if d == 2:
        for q in range(n):
            v = pos[q]
            row = rows[q]
            r = coef[row, 0] + v * (coef[row, 2] + v * (coef[row, 4] + v * coef[row, 6])) - target[0, q]
            res[0, q] = r
            fit += r * r
            r = coef[row, 1] + v * (coef[row, 3] + v * (coef[row, 5] + v * coef[row, 7])) - target[1, q]
            res[1, q] = r
            fit += r * r
    else:
        for q in range(n):
            v = pos[q]
            row = rows[q]
            for dd in range(d):
                c1 = coef[row, d + dd]
                c2 = coef[row, 2 * d + dd]
                c3 = coef[row, 3 * d + dd]
                r = coef[row, dd] + v * (c1 + v * (c2 + v * c3)) - target[dd, q]
                res[dd, q] = r
                fit += r * r
    # the penalty term Σ min(0, τ')². With x = τ'·norm, 0 ≤ x < limit makes τ' = x/norm finite and ≥ 0: its term
    # adds +0 to the sum (which is ≥ +0) and, with a zero weight, at most a zero's sign to the gradient's sums
    # (nothing downstream sees it: the step and the decrease are sums from 0.0). Only the other points are divided
    # out and kept, in order (all of them when norm ≤ 0, NaN, or the penalty weight is not finite).
    kpen = 2.0 * penalty / n
    limit = norm * 1e300 if (norm > 0.0 and 0.0 * kpen == 0.0) else -1.0
    first = n
    last = -1
    for q in range(n):  # the range of those points (vectorised)
        x = dtau[q]
        keep = not ((x >= 0.0) & (x < limit))
        first = min(first, q if keep else n)
        last = max(last, q if keep else -1)
    pen = 0.0
    m = 0
    for q in range(first, last + 1):
        x = dtau[q]
        if not (0.0 <= x < limit):
            dt = x / norm
            dtau[q] = dt
            neg = dt if dt < 0.0 else 0.0
            pen += neg * neg
            kept[m] = q
            m += 1
    return (fit + penalty * pen) / n, norm, m


def _grad_loop(seg, coef, target, big_phi_g, phi_g, total, penalty, tau, dtau, pos, rows, res, kept, m, norm, w, grad):
    """The gradient of eq. 8 (grad[:J]) at the weights :func:`_cost_loop` was last called with, from what it left
    in the scratch arrays; big_phi_g, phi_g: Φ_j, φ_j at the n times (n, J') zero-padded (:func:`_padded`)."""
    n, n_pad = big_phi_g.shape
    n_basis = total.shape[0]
    d = target.shape[0]
    # ∂C/∂τ = 2 r·c_k'(τ) / n per point, c_k' = (a1 + v·(2a2 + 3v·a3))·segments (d = 2 written out, as above)
    scale = float(seg) * (2.0 / n)
    if d == 2:
        for q in range(n):
            v = pos[q]
            row = rows[q]
            acc = 0.0 + res[0, q] * (coef[row, 2] + v * (2.0 * coef[row, 4] + (3.0 * v) * coef[row, 6]))
            acc += res[1, q] * (coef[row, 3] + v * (2.0 * coef[row, 5] + (3.0 * v) * coef[row, 7]))
            w[q] = acc * scale
    else:
        for q in range(n):
            v = pos[q]
            row = rows[q]
            acc = 0.0
            for dd in range(d):
                slope = coef[row, d + dd] + v * (2.0 * coef[row, 2 * d + dd] + (3.0 * v) * coef[row, 3 * d + dd])
                acc += res[dd, q] * slope
            w[q] = acc * scale
    # ∂τ/∂a_j = (Φ_j(t) − τ Φ_j(1)) / norm, ∂τ'/∂a_j = (φ_j(t) − τ' Φ_j(1)) / norm: grad_j = (Σ_t w Φ_j(t) +
    # Σ_t w' φ_j(t) − s Φ_j(1)) / norm with s = Σ_t (w τ + w' τ'), summed over the τ points in order (four a pass,
    # the j lanes side by side), then over the kept τ' points (w' = 2λ min(0, τ') / n)
    for j in range(n_pad):
        grad[j] = 0.0
    s = 0.0
    q = 0
    while q + 4 <= n:
        w0, w1, w2, w3 = w[q], w[q + 1], w[q + 2], w[q + 3]
        s = s + w0 * tau[q] + w1 * tau[q + 1] + w2 * tau[q + 2] + w3 * tau[q + 3]
        for j in range(n_pad):
            grad[j] = (
                grad[j]
                + w0 * big_phi_g[q, j]
                + w1 * big_phi_g[q + 1, j]
                + w2 * big_phi_g[q + 2, j]
                + w3 * big_phi_g[q + 3, j]
            )
        q += 4
    while q < n:
        wq = w[q]
        s += wq * tau[q]
        for j in range(n_pad):
            grad[j] += wq * big_phi_g[q, j]
        q += 1
    kpen = 2.0 * penalty / n
    for i in range(m):
        q = kept[i]
        dt = dtau[q]
        wq = (dt if dt < 0.0 else 0.0) * kpen
        s += wq * dt
        for j in range(n_pad):
            grad[j] += wq * phi_g[q, j]
    for j in range(n_basis):
        grad[j] = (grad[j] - s * total[j]) / norm


def _descend_loop(
    a,
    frozen,
    coef,
    offsets,
    segs,
    target,
    basis_t,
    basis_g,
    total,
    pre,
    rate,
    grow,
    shrink,
    max_iter,
    tol,
    gtol,
    penalty,
):
    """align's descent for every curve in turn (a updated in place) → (costs before, after, last active trial)."""
    k, n_basis = a.shape
    n = basis_t.shape[1] // 2
    d = target.shape[0]
    # the warp's bases as the loops read them: Φ_j, φ_j as rows (J, n) for τ and τ', and as (n, J') for the
    # gradient, J' the next multiple of 8 (zero columns: whole vector registers in its loop over j, no remainder
    # loop; the extra sums are never read). Copied here, in the compiled code: measurably faster loops than with
    # the same arrays made by numpy and passed in.
    big_phi = np.ascontiguousarray(basis_t[:, :n])
    phi = np.ascontiguousarray(basis_t[:, n:])
    n_pad = (n_basis + 7) // 8 * 8
    big_phi_g = np.zeros((n, n_pad))
    phi_g = np.zeros((n, n_pad))
    for q in range(n):
        for j in range(n_basis):
            big_phi_g[q, j] = basis_g[q, j]
            phi_g[q, j] = basis_g[n + q, j]
    tau = np.empty(n)
    dtau = np.empty(n)
    pos = np.empty(n)
    rows = np.empty(n, np.int32)
    res = np.empty((d, n))
    kept = np.empty(n, np.int64)
    w = np.empty(n)
    g = np.empty(n_pad)
    step = np.empty(n_basis)
    trial = np.empty(n_basis)
    cost_before = np.empty(k)
    cost = np.empty(k)
    last = 0
    for c in range(k):
        seg = segs[c]
        off = offsets[c]
        for j in range(n_basis):
            trial[j] = a[c, j]
        lr = rate
        now = 0.0
        it = 0  # trial it of max_iter; 0: the start, whose gradient gives the first step
        while True:  # one place each where the cost and the gradient are evaluated (both inlined)
            new, norm, m = _cost_jit(
                trial, seg, off, coef, target, big_phi, phi, total, penalty, tau, dtau, pos, rows, res, kept
            )
            if it == 0:
                cost_before[c] = new
                if frozen[c]:
                    now = new
                    break
            if it == 0 or new < now:
                _grad_jit(
                    seg, coef, target, big_phi_g, phi_g, total, penalty, tau, dtau, pos, rows, res, kept, m, norm, w, g
                )
                small = it > 0 and now - new < tol * max(now, 1e-12)
                for j in range(n_basis):
                    a[c, j] = trial[j]
                now = new
                _precondition(g, pre, step)  # the next step, P g (kept until the gradient changes)
                if it > 0:
                    lr *= grow
                    decrease = 0.0  # gᵀ P g, the first-order decrease of a unit step
                    for j in range(n_basis):
                        decrease += g[j] * step[j]
                    if small or decrease < gtol * max(new, 1e-300):
                        break
            else:
                lr *= shrink
            it += 1
            if it > max_iter or not lr > 1e-9:
                break
            if it > last:
                last = it
            for j in range(n_basis):
                trial[j] = a[c, j] - lr * step[j]
        cost[c] = now
    return cost_before, cost, last


def _precondition_loop(g, pre, step):
    """step = P g (J,): step_j = Σ_i g_i P_ij summed i = 0, 1, … from 0.0 (the j lanes side by side)."""
    n_basis = step.shape[0]
    for j in range(n_basis):
        step[j] = 0.0
    for i in range(n_basis):
        gi = g[i]
        for j in range(n_basis):
            step[j] += gi * pre[i, j]


_cost_jit: Any = None
_grad_jit: Any = None
_precondition: Any = None
_DESCEND: list[Any] = []


def _compiled() -> Any:
    """The compiled descent (numba, cached on disk beside this module), or None where numba
    does not run (:mod:`.jit`). Its per-evaluation parts are compiled into it (inlined: no call, no reference
    counting of a dozen arrays, per evaluation)."""
    global _cost_jit, _grad_jit, _precondition
    if not _DESCEND:
        numba = jit.numba_module()
        if numba is None:
            _DESCEND.append(None)
        else:
            inline = numba.njit(inline="always")
            _cost_jit, _grad_jit, _precondition = inline(_cost_loop), inline(_grad_loop), inline(_precondition_loop)
            _DESCEND.append(jit.njit(_descend_loop))
    return _DESCEND[0]


def warm_up() -> bool:
    """Compile (or load from the cache) the descent now, on a tiny problem; True where numba is there."""
    if _compiled() is None:
        return False
    t = np.linspace(0.0, 1.0, 12)
    c = np.column_stack([t, t * t])
    align([c, c[::-1].copy()], 0, 5, max_iter=2, engine="numba")
    return True
