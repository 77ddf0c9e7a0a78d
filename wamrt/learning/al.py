"""Autonomous learning (AL) and human-guided autonomous learning (HGAL): REPS over DMP parameters.

Each update draws K rollouts θ_k ~ N(μ, Σ) (DMP parameters, metres), rolls them out with the linear map,
scores them with eq. 5, weights them with REPS (eq. 3) and refits the Gaussian by weighted maximum likelihood,
Σ then regularised by a floor on the exploration standard deviation (docs/learning.md §2). AL starts
from the straight line with Σ0 = σ0²·I; HGAL starts from the HGL result with Σ0 the REPS-weighted covariance
of the user's time-aligned samples in parameter space (:func:`hgal_init`, docs/learning.md §6).

:func:`al` runs S independent simulations at once, in blocks of simulations (arrays (n, K, D), one rollout per
row: one batched Cholesky and product θ = μ + ε·Lᵀ, one call of the compiled rollout-and-reward kernel, one
vectorised η solve, one batched weighted ML per block); :func:`al_reference` is the same math as a plain loop
over one simulation (float64, scalar brentq, the readable reward functions), for checks and timing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Unpack

import numpy as np

from wamrt.sample import Sample
from wamrt.task import Task

from . import reps
from .batch import (
    DIMS,
    TaskModel,
    evaluate_params,
    evaluate_rows,
    initial_mean,
    standard_normal,
    task_model,
    trajectories,
)
from .dmp import DMP, fit_paths
from .hgl import HGLOptions, HGLResult, hgl, merge
from .reward import evaluate

Seed = int | Sequence[int] | np.random.Generator | np.random.SeedSequence | None
BLOCK_COLUMNS = 16384  # rollouts sampled, evaluated and refitted together (several simulations per block)


@dataclass(frozen=True)
class ALConfig:
    """AL settings: K = ``rollouts`` per update, U = ``updates``; exploration and REPS constants."""

    rollouts: int = 20
    updates: int = 100
    sigma0: float = 0.05  # initial exploration std of every parameter (m)
    epsilon: float = 0.75  # REPS KL bound
    floor: float = 0.01  # std added (in quadrature) to Σ after every update (m)
    unbiased: bool = True  # weighted-ML normaliser 1 − Σp² (else plain ML)
    dtype: str = "float32"  # samples, rollouts, rewards (means, covariances and REPS stay float64)
    dmp: DMP = field(default_factory=DMP)


# The settings that reproduce the paper's Table 2 pattern in docs/learning.md §8: small exploration, plain ML,
# no floor (the covariance collapses at few rollouts).
PAPER_LIKE = ALConfig(sigma0=0.02, epsilon=1.0, floor=0.0, unbiased=False)


@dataclass(frozen=True, eq=False)
class ALResult:
    """Final Gaussians and learning curves of S simulations."""

    mean: np.ndarray  # (S, D)
    cov: np.ndarray  # (S, D, D)
    curve: np.ndarray  # (S, U + 1) eq. 5 reward of the mean's rollout before the first and after every update
    rollout_reward: np.ndarray  # (S, U) mean reward of each update's rollouts
    knocked: np.ndarray  # (S,) bottles knocked by the final mean (scaled as in eq. 5)
    config: ALConfig

    @property
    def success(self) -> np.ndarray:
        """(S,) the final mean trajectory knocks no bottle."""
        return self.knocked == 0

    @property
    def reward(self) -> np.ndarray:
        """(S,) eq. 5 reward of the final mean trajectory."""
        return self.curve[:, -1]

    def trajectories(self, task: Task) -> dict[str, np.ndarray]:
        """Final mean trajectories per arm (S, T, 2)."""
        return trajectories(task_model(task, self.config.dmp), self.mean)


def generator(seed: Seed) -> np.random.Generator:
    """AL's random stream: a Generator passed in as it is, else SFC64 seeded by *seed* (an int, a sequence of
    ints, a SeedSequence or None). SFC64 because the compiled normals generate its words themselves, about 3×
    faster than any bit generator's ``random_raw`` (:func:`wamrt.learning.normals.words`)."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.Generator(np.random.SFC64(seed))


def _cholesky(cov: np.ndarray) -> np.ndarray:
    """Batched lower Cholesky factors; falls back to a clipped eigen-factor where Σ is not numerically PD."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        if cov.ndim > 2:  # the eigen-factor only for the matrices that are not PD (the rest keep Cholesky's)
            return np.stack([_cholesky(c) for c in cov.reshape(-1, *cov.shape[-2:])]).reshape(cov.shape)
        w, v = np.linalg.eigh(cov)
        return v * np.sqrt(np.maximum(w, 1e-12))[..., None, :]


def _initial(model: TaskModel, config: ALConfig, sims: int, mean: np.ndarray | None, cov: np.ndarray | None):
    d = model.dim
    mu = initial_mean(model) if mean is None else np.asarray(mean, dtype=float)
    sigma = config.sigma0**2 * np.eye(d) if cov is None else np.asarray(cov, dtype=float)
    return np.broadcast_to(mu, (sims, d)).copy(), np.broadcast_to(sigma, (sims, d, d)).copy()


def al(
    task: Task,
    config: ALConfig = ALConfig(),
    rng: Seed = None,
    sims: int = 1,
    mean: np.ndarray | None = None,
    cov: np.ndarray | None = None,
) -> ALResult:
    """Run S = ``sims`` independent AL simulations together, from ``mean`` (D,)|(S, D) and ``cov``
    (D, D)|(S, D, D) (default: the straight line and σ0²·I)."""
    rng = generator(rng)
    model = task_model(task, config.dmp)
    dtype = np.dtype(config.dtype)
    mu, sigma = _initial(model, config, sims, mean, cov)
    s, d, k, u_max = sims, model.dim, config.rollouts, config.updates
    curve = np.empty((s, u_max + 1))
    rollout_reward = np.empty((s, u_max))
    curve[:, 0], knocked = evaluate_params(model, mu.T)
    eta = np.full(s, np.nan)  # each simulation's REPS temperature in the last update (none yet)
    blk = max(1, min(s, BLOCK_COLUMNS // k))  # simulations per block: keeps the (D, blk·K) arrays in cache
    # the weighted ML product in the samples' precision only when K ≥ 2D: with fewer rollouts Σ is rank-deficient
    # but for its jitter, and float32 rounding of AᵀA makes it indefinite (a fallback to eigh in up to 40 % of
    # the paper variant's updates); in float64 it never is, and at that K the float64 product costs less than
    # the fallback did. At K ≥ 2D the rank is full and float32 is faster.
    wide = k >= 2 * d
    for u in range(u_max):
        for b0 in range(0, s, blk):
            b = slice(b0, min(b0 + blk, s))
            n = b.stop - b.start
            chol_t = _cholesky(sigma[b]).astype(dtype).transpose(0, 2, 1)
            eps = standard_normal(rng, (n, k, d), dtype)
            theta = mu[b].astype(dtype)[:, None, :] + eps @ chol_t  # θ_k ~ N(μ, Σ), one per row: (n, K, D)
            rewards = evaluate_rows(model, theta.reshape(n * k, d))[0].reshape(n, k)  # eq. 5
            w = reps.weights_batch(rewards, config.epsilon, start=eta[b])  # eq. 3, from the last update's η
            eta[b] = w.eta
            mean_b, cov_b = reps.weighted_ml(theta if wide else theta.astype(np.float64), w.p, config.unbiased)
            mu[b], sigma[b] = mean_b, reps.regularise(cov_b, config.floor, out=cov_b)
            rollout_reward[b, u] = rewards.mean(axis=1)
        curve[:, u + 1], knocked = evaluate_params(model, mu.T)
    return ALResult(mu, sigma, curve, rollout_reward, knocked, config)


def al_reference(
    task: Task,
    config: ALConfig = ALConfig(),
    rng: Seed = None,
    mean: np.ndarray | None = None,
    cov: np.ndarray | None = None,
) -> ALResult:
    """One AL simulation as a plain loop: the math of :func:`al` with no batching (float64, brentq, the
    readable eq. 5 functions). Draws the same random numbers as ``al(..., sims=1)`` with ``dtype`` float64."""
    rng = generator(rng)
    model = task_model(task, config.dmp)
    mu, sigma = (a[0] for a in _initial(model, config, 1, mean, cov))
    d, k = model.dim, config.rollouts
    curve, rollout_reward = [float(evaluate(task, trajectories(model, mu)).reward)], []
    for _ in range(config.updates):
        chol = _cholesky(sigma)
        eps = standard_normal(rng, (1, k, d), config.dtype)[0].astype(float)
        theta = mu + eps @ chol.T  # (K, D)
        rewards = evaluate(task, trajectories(model, theta)).reward  # eq. 5, per rollout
        w = reps.weights(rewards, config.epsilon)  # eq. 3
        mu, sigma = reps.weighted_ml(theta, w.p, config.unbiased)
        sigma = reps.regularise(sigma, config.floor)
        rollout_reward.append(float(rewards.mean()))
        curve.append(float(evaluate(task, trajectories(model, mu)).reward))
    knocked = evaluate(task, trajectories(model, mu)).knocked
    curves = np.array([curve]), np.array([rollout_reward])
    return ALResult(mu[None], sigma[None], *curves, np.atleast_1d(knocked), config)


# --- HGAL ---------------------------------------------------------------------------------------------------


def hgal_init(
    task: Task,
    samples: Sequence[Sample],
    result: HGLResult,
    config: ALConfig = ALConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """HGAL's initial Gaussian, the distribution HGL's own merge implies (docs/learning.md §6).

    Every sample k becomes the full trajectory HGL averages, eq. 4 with its *aligned* segment
    (original[:I_cut,min] ++ aligned_k ++ original[I_con,max + 1:], per arm), fitted to DMP parameters θ_k.
    Mean: the DMP fit of the HGL trajectory (= Σ p_k θ_k, the fit being linear). Covariance: the weighted ML
    covariance of the θ_k with HGL's REPS weights p_k (``config.unbiased`` picks the normaliser, as in AL's
    updates), then ``config.floor``² on the diagonal. When the samples give no spread (one sample, or all the
    weight on one with the unbiased normaliser) the exploration is AL's own, σ0²·I (``config.sigma0``), so
    that HGAL from one user trial still explores, with or without a floor.
    """
    model = task_model(task, config.dmp)
    k = len(samples)
    parts = []
    for i, a in enumerate(task.arms):  # per arm, rows j < K: sample j's eq. 4 trajectory; row K: HGL's own
        cut, con = result.cut_min[a.arm], result.con_max[a.arm]
        paths = [merge(s.arm(a.arm).original, result.aligned[a.arm][j], cut, con) for j, s in enumerate(samples)]
        arm = slice(DIMS * i, DIMS * (i + 1))
        ends = model.starts[arm], model.goals[arm]
        parts.append(fit_paths(model.rmap, [p[:, :DIMS] for p in [*paths, result.trajectories[a.arm]]], *ends))
    theta = np.concatenate(parts, axis=1)  # (K + 1, D): params_of's resampling and fit, all paths at once
    mean, fitted = theta[k].copy(), theta[:k]
    _, cov = reps.weighted_ml(fitted, result.weights, config.unbiased)
    if len(samples) < 2 or not np.trace(cov) > 0:
        cov = config.sigma0**2 * np.eye(model.dim)
    return mean, reps.regularise(cov, config.floor)


def hgal(
    task: Task,
    samples: Sequence[Sample],
    config: ALConfig = ALConfig(),
    rng: Seed = None,
    sims: int = 1,
    hgl_epsilon: float = 0.5,
    **hgl_options: Unpack[HGLOptions],
) -> tuple[HGLResult, ALResult]:
    """HGL on the samples (``hgl_options``: its alignment reference and options), then AL from its result with
    the weighted spread of the aligned samples as exploration (HGAL, :func:`hgal_init`)."""
    first = hgl(samples, task, hgl_epsilon, **hgl_options)
    mean, cov = hgal_init(task, samples, first, config)
    return first, al(task, config, rng, sims, mean, cov)
