"""Discrete DMPs without the (g − y0) factor, and their linear rollout map.

One transformation system per Cartesian coordinate (Ijspeert et al. 2013, with the Hoffmann/Pastor forcing
term that drops (g − y0), which would vanish on the task's constant-x line; docs/learning.md §3):

    τ ż = α_z (β_z (g − y) − z) + f(x),   τ ẏ = z,   τ ẋ = −α_x x,   x(0) = 1
    f(x) = α_z β_z · x · Σ_i ψ_i w_i / Σ_i ψ_i,   ψ_i Gaussians equally spaced in normalised time s = −ln(x)/α_x

so a constant w shifts the attractor's goal by w metres. Integration: semi-implicit Euler, ``substeps`` per
output interval, ``n_points`` outputs over ``duration`` (τ = duration).

With y0, g, τ fixed and no coupling terms the integration is linear in the weights, so every rollout is
``y(t) = g + (y0 − g)·h(t) + B(t)·θ``: h is the unforced response, B the responses to unit parameters
(:class:`RolloutMap`). The parameters θ are not the raw weights: each column of B is scaled to a peak of 1 m
(exploration noise is then in metres on every basis), and with ``pin_end`` they span only the weights that
leave the position and velocity at t = τ untouched, so every rollout ends at the goal (eq. 5 rewards a short
path, and a rollout that stops short of B would otherwise look better).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np


@dataclass(frozen=True)
class DMP:
    """DMP constants (one set for every coordinate)."""

    n_basis: int = 15
    n_points: int = 100
    duration: float = 10.0  # s; τ, and the time of the last output point
    alpha_z: float = 25.0
    beta_z: float = 6.25  # α_z / 4: critically damped
    alpha_x: float = 4.6  # phase x(τ) = 0.01
    width: float = 0.6  # basis standard deviation, in centre spacings
    substeps: int = 10
    pin_end: bool = True
    ridge: float = 1e-8  # relative ridge of the least-squares fit

    @property
    def dt(self) -> float:
        return self.duration / (self.n_points - 1)

    @property
    def times(self) -> np.ndarray:
        return np.linspace(0.0, self.duration, self.n_points)

    @property
    def n_params(self) -> int:
        """Parameters per coordinate (two fewer with ``pin_end``)."""
        return self.n_basis - 2 if self.pin_end else self.n_basis


def phase(dmp: DMP, t: np.ndarray) -> np.ndarray:
    """Canonical system x(t) = exp(−α_x t / τ)."""
    return np.exp(-dmp.alpha_x * np.asarray(t, dtype=float) / dmp.duration)


def features(dmp: DMP, x: np.ndarray) -> np.ndarray:
    """Forcing features α_z β_z · x · ψ_i(x) / Σ_j ψ_j(x): ``(...)`` phases → ``(..., n_basis)``."""
    x = np.asarray(x, dtype=float)
    s = -np.log(np.maximum(x, 1e-300)) / dmp.alpha_x  # normalised time of the phase
    centres = np.linspace(0.0, 1.0, dmp.n_basis)
    sigma = dmp.width / max(dmp.n_basis - 1, 1)
    psi = np.exp(-0.5 * ((s[..., None] - centres) / sigma) ** 2)
    return dmp.alpha_z * dmp.beta_z * x[..., None] * psi / psi.sum(axis=-1, keepdims=True)


@overload
def integrate(
    dmp: DMP, y0: float | np.ndarray, g: float | np.ndarray, w: np.ndarray, velocity: Literal[False] = False
) -> np.ndarray: ...
@overload
def integrate(
    dmp: DMP, y0: float | np.ndarray, g: float | np.ndarray, w: np.ndarray, velocity: Literal[True]
) -> tuple[np.ndarray, np.ndarray]: ...
def integrate(
    dmp: DMP, y0: float | np.ndarray, g: float | np.ndarray, w: np.ndarray, velocity: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Step-by-step semi-implicit Euler of the DMP for raw weights ``w`` (..., n_basis) → positions (..., T).

    ``y0`` and ``g`` broadcast against ``w.shape[:-1]``. With ``velocity`` also returns ẏ = z/τ (..., T).
    """
    w = np.asarray(w, dtype=float)
    batch = w.shape[:-1]
    y = np.array(np.broadcast_to(np.asarray(y0, dtype=float), batch))
    g = np.broadcast_to(np.asarray(g, dtype=float), batch)
    z = np.zeros(batch)
    tau, h = dmp.duration, dmp.dt / dmp.substeps
    ys, vs = np.empty((*batch, dmp.n_points)), np.empty((*batch, dmp.n_points))
    ys[..., 0], vs[..., 0] = y, 0.0
    forcing = features(dmp, phase(dmp, h * np.arange((dmp.n_points - 1) * dmp.substeps))) @ w[..., None]
    for n in range(dmp.n_points - 1):
        for i in range(dmp.substeps):
            f = forcing[..., n * dmp.substeps + i, 0]
            z = z + h / tau * (dmp.alpha_z * (dmp.beta_z * (g - y) - z) + f)
            y = y + h / tau * z
        ys[..., n + 1], vs[..., n + 1] = y, z / tau
    return (ys, vs) if velocity else ys


@dataclass(frozen=True, eq=False)
class RolloutMap:
    """The DMP's rollouts as one linear map: ``y = g + (y0 − g)·h + basis @ θ`` per coordinate."""

    dmp: DMP
    h: np.ndarray  # (T,) unforced response from y0 = 1 to g = 0
    basis: np.ndarray  # (T, P) response to each unit parameter
    to_weights: np.ndarray  # (n_basis, P) raw DMP weights of each parameter
    fit_matrix: np.ndarray  # (P, T) ridge least-squares inverse of basis

    def base(self, y0: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Unforced responses (..., T, d) for starts and goals (..., d)."""
        y0, g = np.asarray(y0, dtype=float), np.asarray(g, dtype=float)
        return g[..., None, :] + (y0 - g)[..., None, :] * self.h[:, None]


@functools.lru_cache(maxsize=16)
def rollout_map(dmp: DMP) -> RolloutMap:
    """Precompute h, B and the fit matrix by integrating the unit responses once."""
    nb = dmp.n_basis
    h = integrate(dmp, 1.0, 0.0, np.zeros(nb))
    resp, vel = integrate(dmp, 0.0, 0.0, np.eye(nb), velocity=True)  # (nb, T) each
    resp, vel = resp.T, vel.T
    if dmp.pin_end:
        # null space of [y(τ); ẏ(τ)] as functions of the weights: rollouts keep the unforced end state
        peak = np.abs(resp).max(axis=0)
        end = np.vstack([resp[-1] / np.linalg.norm(resp[-1]), vel[-1] / np.linalg.norm(vel[-1])]) / peak
        null = np.linalg.svd(end)[2][2:].T / peak[:, None]
    else:
        null = np.eye(nb)
    cols = resp @ null
    to_weights = null / np.abs(cols).max(axis=0)  # each parameter moves the path by at most 1 m
    basis = resp @ to_weights
    basis[np.abs(basis) < 1e-15] = 0.0  # no denormals in the float32 copies
    gram = basis.T @ basis
    lam = dmp.ridge * np.trace(gram) / gram.shape[0]
    fit_matrix = np.linalg.solve(gram + lam * np.eye(gram.shape[0]), basis.T)
    for a in (h, basis, to_weights, fit_matrix):
        a.flags.writeable = False
    return RolloutMap(dmp, h, basis, to_weights, fit_matrix)


def rollout(rmap: RolloutMap, y0: np.ndarray, g: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Trajectories (..., T, d) for parameters θ (..., d, P), starts and goals (d,) (or broadcastable)."""
    theta = np.asarray(theta, dtype=float)
    return rmap.base(y0, g) + np.swapaxes(theta @ rmap.basis.T, -1, -2)


@functools.lru_cache(maxsize=256)
def _grid(n: int) -> np.ndarray:
    """``np.linspace(0, 1, n)``, made once per n (read-only)."""
    g = np.linspace(0.0, 1.0, n)
    g.flags.writeable = False
    return g


@functools.lru_cache(maxsize=256)
def _stencil(n_src: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What ``np.interp(linspace(0, 1, n), linspace(0, 1, n_src), ·)`` does at each output point, once per
    (n_src, n): the source interval j (n,), the offset x − x_j, the interval width x_{j+1} − x_j (both (n,)), and
    where the output is the source point y_j itself (x on x_j, or past the last source point: np.interp's cases).
    """
    src, dst = _grid(n_src), _grid(n)
    j = np.searchsorted(src, dst, side="right") - 1  # src[j] ≤ x < src[j + 1] (np.interp's binary search)
    exact = (j < 0) | (j >= n_src - 1)
    j = np.clip(j, 0, n_src - 1)
    exact |= src[j] == dst
    nxt = np.minimum(j + 1, n_src - 1)
    out = (j, dst - src[j], np.where(exact, 1.0, src[nxt] - src[j]), exact)  # (no width where y_j is taken)
    for a in out:
        a.flags.writeable = False
    return out


def resample_many(trajs: np.ndarray, n: int) -> np.ndarray:
    """:func:`resample` of every trajectory of a stack (..., N, d) → (..., n, d), the same bits as one
    ``np.interp`` per trajectory and coordinate: y_j + (y_{j+1} − y_j)/(x_{j+1} − x_j)·(x − x_j), the slope and
    the product in that order, and y_j itself where x is x_j (or beyond the last source point)."""
    trajs = np.asarray(trajs, dtype=float)
    if trajs.shape[-2] < 2 or not np.isfinite(trajs).all():  # np.interp's own NaN and one-point rules
        flat = trajs.reshape(-1, *trajs.shape[-2:])
        return np.stack([resample(t, n) for t in flat]).reshape(*trajs.shape[:-2], n, trajs.shape[-1])
    j, off, width, exact = _stencil(trajs.shape[-2], n)
    y0 = trajs[..., j, :]
    nxt = np.minimum(j + 1, trajs.shape[-2] - 1)
    slope = (trajs[..., nxt, :] - y0) / width[:, None]
    out = slope * off[:, None] + y0
    return np.where(exact[:, None], y0, out)


def resample(traj: np.ndarray, n: int) -> np.ndarray:
    """Linear resampling of (N, d) points, equally spaced in time, to n points over the same time span."""
    traj = np.asarray(traj, dtype=float)
    if len(traj) >= 2 and np.isfinite(traj).all():
        return resample_many(traj, n)
    src, dst = _grid(len(traj)), _grid(n)
    return np.stack([np.interp(dst, src, traj[:, j]) for j in range(traj.shape[1])], axis=1)


def fit(rmap: RolloutMap, traj: np.ndarray, y0: np.ndarray | None = None, g: np.ndarray | None = None) -> np.ndarray:
    """Parameters θ (..., d, P) whose rollout best matches ``traj`` (..., T, d) in position (ridge least squares).

    ``traj`` is resampled to the DMP's ``n_points`` over its duration if its length differs (then it must be
    2-D). Start and goal default to the demonstration's first and last points.
    """
    traj = np.asarray(traj, dtype=float)
    if traj.shape[-2] != rmap.dmp.n_points:
        traj = resample(traj, rmap.dmp.n_points)
    y0 = traj[..., 0, :] if y0 is None else np.asarray(y0, dtype=float)
    g = traj[..., -1, :] if g is None else np.asarray(g, dtype=float)
    resid = traj - rmap.base(y0, g)
    return np.swapaxes(rmap.fit_matrix @ resid, -1, -2)


def fit_paths(rmap: RolloutMap, paths: Sequence[np.ndarray], y0: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``fit(rmap, resample(p, n_points), y0, g).reshape(-1)`` for each path p (N_k, d), stacked (K, d·P): the
    same bits, with one resampling of all paths of one length (:func:`resample_many`) and one batched product
    (the same matrix product per path)."""
    n = rmap.dmp.n_points
    stack = [np.asarray(p, dtype=float) for p in paths]
    if len({p.shape for p in stack}) == 1:
        traj = resample_many(np.stack(stack), n)
    else:
        traj = np.stack([resample(p, n) for p in stack])
    return fit(rmap, traj, y0, g).reshape(len(stack), -1)


def weights(rmap: RolloutMap, theta: np.ndarray) -> np.ndarray:
    """Raw DMP weights (..., n_basis) of parameters θ (..., P), for :func:`integrate`."""
    return np.asarray(theta, dtype=float) @ rmap.to_weights.T
