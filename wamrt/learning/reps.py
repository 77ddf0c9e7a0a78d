"""Episodic Relative Entropy Policy Search: the temperature η, the sample weights of eq. 3, weighted ML updates.

REPS maximises the expected return subject to KL(π ‖ q) ≤ ε. In sample form each rollout k gets the weight
d_k = exp(R_k / η) (eq. 3), p_k = d_k / Σ_j d_j, with η the minimiser of the convex dual

    g(η) = η·ε + η·log( (1/K) Σ_k exp(r_k / η) ) + R_max,     r_k = R_k − R_max ≤ 0   (max-subtracted form)

whose derivative is g'(η) = ε − KL(p ‖ uniform), KL(p ‖ uniform) = Σ_k p_k log(K p_k). So at the optimum the
sample KL equals ε; when ε ≥ log(K / ties at the max) there is no interior optimum and all the weight goes to
the best rollout(s). Rewards are first normalised to r ∈ [−1, 0] (r = (R − R_max)/(R_max − R_min)), which leaves
the weights unchanged (they are invariant under R → aR + b, a > 0) and gives η a fixed scale; η is reported
in reward units. See docs/learning.md §1–2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq
from scipy.special import logsumexp

from . import jit
from .normals import LN2_HI, LN2_LO  # fdlibm's split of ln 2, shared with the normals' log

ETA_MIN = 1e-12  # normalised units; exp(−1/η) underflows to 0 long before this
ETA_MAX = 1e6


@dataclass(frozen=True)
class RepsWeights:
    """The sample weights ``p`` (..., K) (sum 1), the temperature ``eta`` (reward units; inf if all rewards tie)."""

    p: np.ndarray
    eta: np.ndarray | float
    kl: np.ndarray | float  # sample KL(p ‖ uniform)


def normalise(rewards: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """r = (R − R_max)/(R_max − R_min) ∈ [−1, 0] along the last axis, and the span (0 where all rewards tie)."""
    r = np.asarray(rewards, dtype=float)
    hi, lo = r.max(axis=-1, keepdims=True), r.min(axis=-1, keepdims=True)
    span = hi - lo
    return (r - hi) / np.where(span > 0, span, 1.0), span[..., 0]


def dual(eta: float, r: np.ndarray, epsilon: float) -> float:
    """g(η) − R_max for max-subtracted returns r ≤ 0 (1-D)."""
    return eta * epsilon + eta * (logsumexp(r / eta) - np.log(r.size))


def dual_grad(eta: float, r: np.ndarray, epsilon: float) -> float:
    """g'(η) = ε + log mean e_k − Σ e_k r_k / (η Σ e_k), e_k = exp(r_k / η); equals ε − KL(p ‖ uniform)."""
    e = np.exp(r / eta)
    s = e.sum()
    return epsilon + np.log(s / r.size) - (e * r).sum() / (eta * s)


def sample_kl(p: np.ndarray) -> np.ndarray:
    """Σ p_k log(K p_k) along the last axis (0 for uniform weights)."""
    p = np.asarray(p, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, p * np.log(p * p.shape[-1]), 0.0)
    return terms.sum(axis=-1)


def effective_sample_size(p: np.ndarray) -> np.ndarray:
    """ESS = 1 / Σ p_k²."""
    return 1.0 / (np.asarray(p) ** 2).sum(axis=-1)


def _softmax(r: np.ndarray, eta: np.ndarray) -> np.ndarray:
    e = np.exp(r / eta[..., None])  # eq. 3: d_k = exp(R_k / η), max-subtracted so the best gives 1
    return e / e.sum(axis=-1, keepdims=True)


def weights(rewards: np.ndarray, epsilon: float = 0.5) -> RepsWeights:
    """REPS weights of one set of returns (K,), η by a bracketed root of g'(η) (brentq)."""
    r, span = normalise(np.asarray(rewards, dtype=float).reshape(-1))
    k = r.size
    if span <= 0:
        return RepsWeights(np.full(k, 1.0 / k), np.inf, 0.0)
    if dual_grad(ETA_MIN, r, epsilon) >= 0:  # ε ≥ log(K / ties): optimum at the lower bound
        eta = ETA_MIN
    else:
        eta = brentq(dual_grad, ETA_MIN, ETA_MAX, args=(r, epsilon), xtol=1e-14, rtol=1e-12, maxiter=500)
    p = _softmax(r, np.asarray(eta))
    return RepsWeights(p, float(eta * span), float(sample_kl(p)))


def weights_batch(
    rewards: np.ndarray,
    epsilon: float = 0.5,
    tol: float = 1e-10,
    max_iter: int = 100,
    engine: str = "auto",
    start: np.ndarray | None = None,
) -> RepsWeights:
    """REPS weights for many independent sets at once: ``(..., K)`` returns → ``(..., K)`` weights.

    Solves KL(η) = ε (i.e. g'(η) = 0) for every set together by safeguarded Newton on u = log η: KL decreases
    monotonically in u with dKL/du = −Var_p(r)/η²; a bracket [lo, hi] is kept and a step that leaves it is
    replaced by bisection. The first guess is the small-KL expansion KL ≈ Var/(2η²), or ``start`` (...,) where
    it is finite and positive: an η in reward units to begin from (AL passes the previous update's, which
    takes Newton there in fewer steps; the root is the same to ``tol``). ``engine``: ``"numpy"`` all sets as
    arrays (the reference), ``"numba"`` the same iteration compiled, one set after another (``"auto"``: numba
    where it imports).
    """
    rewards = np.asarray(rewards, dtype=float)
    batch, k = rewards.shape[:-1], rewards.shape[-1]
    whole = _compiled() if engine != "numpy" else None
    if engine == "numba" and whole is None:
        raise RuntimeError("weights_batch(engine='numba'): numba does not run in this process")
    if whole is not None:  # every step of the numpy path below, compiled, one set after another
        n = int(np.prod(batch))
        begin = np.full(n, np.nan) if start is None else np.broadcast_to(np.asarray(start, dtype=float), batch)
        p, eta_out, kl = np.empty((n, k)), np.empty(n), np.empty(n)
        whole(
            np.ascontiguousarray(rewards.reshape(n, k)),
            np.ascontiguousarray(begin).reshape(n),
            float(epsilon),
            float(tol),
            int(max_iter),
            p,
            eta_out,
            kl,
        )
        return RepsWeights(p.reshape(*batch, k), eta_out.reshape(batch), kl.reshape(batch))
    r, span = normalise(rewards)
    r2 = r.reshape(-1, k)
    n = r2.shape[0]
    ties = (r2 == 0).sum(axis=-1)
    live = (span.reshape(-1) > 0) & (np.log(k / np.maximum(ties, 1)) > epsilon)
    u = np.full(n, np.log(ETA_MIN))
    lo, hi = np.full(n, np.log(ETA_MIN)), np.full(n, np.log(ETA_MAX))
    guess = np.maximum(r2.std(axis=-1) / np.sqrt(2.0 * epsilon), 1e-6)  # small-KL expansion KL ≈ Var/(2η²)
    if start is not None:  # η in reward units → the normalised returns' units
        with np.errstate(divide="ignore", invalid="ignore"):
            given = np.broadcast_to(np.asarray(start, dtype=float), batch).reshape(-1) / span.reshape(-1)
        usable = np.isfinite(given) & (given > ETA_MIN) & (given < ETA_MAX)
        guess = np.where(usable, given, guess)
    u[live] = np.log(guess[live])
    idx = np.flatnonzero(live)
    for _ in range(max_iter):
        if idx.size == 0:
            break
        eta = np.exp(u[idx])
        rr = r2[idx]
        z = rr / eta[:, None]
        e = np.exp(z)
        s = e.sum(axis=-1)
        p = e / s[:, None]
        mean = (p * rr).sum(axis=-1)
        kl = (p * z).sum(axis=-1) - np.log(s / k)  # Σ p log(K p) with log p = z − log s
        var = np.maximum((p * rr * rr).sum(axis=-1) - mean * mean, 0.0)
        f = kl - epsilon
        done = np.abs(f) < tol
        above = f > 0  # KL too large: η must grow
        lo[idx] = np.where(above, u[idx], lo[idx])
        hi[idx] = np.where(above, hi[idx], u[idx])
        slope = var / (eta * eta)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            step = np.where(slope > 0, u[idx] + f / slope, np.nan)
        bad = ~((step > lo[idx]) & (step < hi[idx]))
        u_new = np.where(bad, 0.5 * (lo[idx] + hi[idx]), step)
        u[idx] = np.where(done, u[idx], u_new)
        idx = idx[~done & (hi[idx] - lo[idx] > 1e-15)]
    eta_n = np.where(span.reshape(-1) > 0, np.exp(u), np.inf)
    with np.errstate(invalid="ignore"):
        p = np.where((span.reshape(-1) > 0)[:, None], _softmax(r2, np.where(np.isfinite(eta_n), eta_n, 1.0)), 1.0 / k)
    eta_out = np.full(n, np.inf)
    finite = np.isfinite(eta_n)
    eta_out[finite] = eta_n[finite] * span.reshape(-1)[finite]
    return RepsWeights(p.reshape(*batch, k), eta_out.reshape(batch), sample_kl(p).reshape(batch))


def weighted_ml(samples: np.ndarray, p: np.ndarray, unbiased: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Weighted maximum-likelihood Gaussian of ``samples`` (..., K, D) with weights ``p`` (..., K), Σp = 1.

    μ' = Σ p_k θ_k;  Σ' = Σ p_k (θ_k − μ')(θ_k − μ')ᵀ / Z, with Z = 1 − Σ p_k² (unbiased) or Z = 1 (plain ML).
    When one sample carries all the weight Z → 0 and the unbiased covariance is taken as 0.
    """
    theta = np.asarray(samples)
    if theta.dtype != np.float32:
        theta = theta.astype(float)
    p = np.asarray(p, dtype=float)
    mean = np.einsum("...kd,...k->...d", theta, p)
    delta = theta - mean[..., None, :].astype(theta.dtype)  # float32 samples stay float32 (accuracy ~1e-7)
    delta *= np.sqrt(p).astype(delta.dtype)[..., :, None]
    cov = (np.swapaxes(delta, -1, -2) @ delta).astype(float)  # AᵀA
    return mean, _normalised(cov, p, unbiased)


def _normalised(cov: np.ndarray, p: np.ndarray, unbiased: bool) -> np.ndarray:
    if unbiased:
        z = 1.0 - (p * p).sum(axis=-1)
        cov = cov / np.where(z > 1e-12, z, np.inf)[..., None, None]
    sym = cov + np.swapaxes(cov, -1, -2)
    sym *= 0.5
    return sym


def weighted_ml_columns(samples: np.ndarray, p: np.ndarray, unbiased: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """:func:`weighted_ml` for samples as columns, (..., D, K): the batched learners' layout."""
    theta = np.asarray(samples)
    if theta.dtype != np.float32:
        theta = theta.astype(float)
    p = np.asarray(p, dtype=float)
    mean = np.einsum("...dk,...k->...d", theta, p)
    delta = theta - mean[..., None].astype(theta.dtype)  # float32 samples stay float32 (accuracy ~1e-7)
    delta *= np.sqrt(p).astype(delta.dtype)[..., None, :]
    cov = (delta @ np.swapaxes(delta, -1, -2)).astype(float)  # A Aᵀ: numpy's symmetric rank-k product
    return mean, _normalised(cov, p, unbiased)


def regularise(cov: np.ndarray, floor: float = 0.0, jitter: float = 1e-10, out: np.ndarray | None = None) -> np.ndarray:
    """Σ + (floor² + jitter)·I: a floor on the exploration standard deviation (weight units) and PD jitter.

    With ``out`` (which may be ``cov`` itself) the sum is written there, the diagonal alone updated in place."""
    if out is None:
        return cov + (floor * floor + jitter) * np.eye(cov.shape[-1])
    if out is not cov:
        out[...] = cov
    np.einsum("...ii->...i", out)[...] += floor * floor + jitter  # a writeable view of every diagonal
    return out


# --- weights_batch compiled (numba): every step for one set after another ------------------------------------

# exp of z ≤ 0 for the compiled loop: fdlibm's algorithm (e_exp.c) with its published constants, in our code.
# z = k·ln 2 + r, |r| ≤ ½ ln 2, with k = trunc(z/ln 2 − ½) and ln 2 = LN2_HI + LN2_LO (k·LN2_HI exact);
# exp(r) = 1 − ((lo − r·c/(2 − c)) − hi), c = r − r²·(P1 + r²·(P2 + … + r²·P5)); then 2^k on the exponent bits.
# Where 2^k·exp(r) would leave the normal range (k < −1021: below about 3.1·10⁻³⁰⁸, z < −708.0) the result is
# flushed to 0: a REPS weight that small, beside the best rollout's 1, changes no sum. Elsewhere within 1 ulp
# of the correctly rounded exp (tests), and no libm: the same bits on every machine, and a loop that vectorises.
EXP_INV_LN2 = 1.44269504088896338700e00  # 0x3FF71547652B82FE
EXP_P1 = 1.66666666666666019037e-01  # 0x3FC555555555553E
EXP_P2 = -2.77777777770155933842e-03  # 0xBF66C16C16BEBD93
EXP_P3 = 6.61375632143793436117e-05  # 0x3F11566AAF25DE2C
EXP_P4 = -1.65339022054652515390e-06  # 0xBEBBBD41C5D26BF1
EXP_P5 = 4.13813679705723846039e-08  # 0x3E66376972BEA4D0
EXP_LOWEST_K = -1021  # 2^k·y stays a normal float for k ≥ this (y ≥ ½√2)


def _exp_loop(z, out, out_bits, ks, m):  # pragma: no cover - compiled by numba
    """out[:m] = exp(z[:m]) for z ≤ 0 (module comment above); out_bits an int64 view of out, ks (≥ m) scratch."""
    for j in range(m):  # the reduction and the polynomial: vectorised
        x = max(z[j], -745.0)
        k = np.trunc(x * EXP_INV_LN2 - 0.5)
        hi = x - k * LN2_HI
        lo = k * LN2_LO
        r = hi - lo
        r2 = r * r
        c = r - r2 * (EXP_P1 + r2 * (EXP_P2 + r2 * (EXP_P3 + r2 * (EXP_P4 + r2 * EXP_P5))))
        out[j] = 1.0 - ((lo - np.divide(r * c, 2.0 - c)) - hi)
        ks[j] = max(k, -1100.0)
    for j in range(m):  # 2^k on the exponent bits, 0 below the normal range: vectorised (k through int32)
        k64 = np.int64(np.int32(ks[j]))
        out_bits[j] = out_bits[j] + (k64 << 52) if k64 >= EXP_LOWEST_K else 0


def _weights_loop(rewards, start, epsilon, tol, max_iter, p, eta_out, kl_out):  # pragma: no cover - numba
    """weights_batch for the sets (rows) of ``rewards`` (n, K): normalise, the first guess (or ``start``, η in
    reward units, NaN for none), the safeguarded Newton on u = log η, the weights, η in reward units and the
    sample KL, into p (n, K), eta_out (n,), kl_out (n,).

    The numpy path's steps, arranged for speed: per Newton step z = r/η and e = exp(z) in vectorised loops
    (:func:`_exp_loop`), then the unnormalised sums Σe, Σe·r, Σe·r², Σe·z side by side (mean = Σe·r / Σe, …) and
    KL = Σp·z − log(Σe / K) (log p = z − log Σe). Its sums are sequential where numpy's are pairwise, so the
    two agree to rounding (tests)."""
    n, k = rewards.shape
    r = np.empty(k)
    z = np.empty(k)
    e = np.empty(k)
    e_bits = e.view(np.int64)
    ks = np.empty(k)
    u_min, u_max = np.log(ETA_MIN), np.log(ETA_MAX)
    for i in range(n):
        top = rewards[i, 0]
        bottom = top
        finite = True
        for j in range(k):
            x = rewards[i, j]
            finite = finite and not np.isnan(x)
            top = max(top, x)
            bottom = min(bottom, x)
        span = top - bottom
        if not (finite and span > 0):  # every reward ties (or one is NaN): uniform weights, η = ∞
            p[i, :] = 1.0 / k
            eta_out[i] = np.inf
            kl_out[i] = 0.0
            continue
        ties = 0
        total = 0.0
        for j in range(k):
            r[j] = (rewards[i, j] - top) / span
            ties += r[j] == 0.0
            total += r[j]
        u = u_min
        fresh = False  # e, z, s0 and sz are already those of the final η (Newton stopped on the tolerance)
        s0 = sz = 0.0
        if np.log(k / max(ties, 1)) > epsilon:  # an interior optimum
            mean = total / k
            sq = 0.0
            for j in range(k):
                sq += (r[j] - mean) * (r[j] - mean)
            guess = max(np.sqrt(sq / k) / np.sqrt(2.0 * epsilon), 1e-6)  # KL ≈ Var/(2η²)
            given = start[i] / span
            if np.isfinite(given) and given > ETA_MIN and given < ETA_MAX:
                guess = given
            u = np.log(guess)
            lo, hi = u_min, u_max
            for _ in range(max_iter):
                eta = np.exp(u)
                for j in range(k):
                    z[j] = np.divide(r[j], eta)
                _exp_jit(z, e, e_bits, ks, k)
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                sz = 0.0
                for j in range(k):
                    s0 += e[j]
                    s1 += e[j] * r[j]
                    s2 += e[j] * r[j] * r[j]
                    sz += e[j] * z[j]
                mean = s1 / s0
                f = sz / s0 - np.log(s0 / k) - epsilon  # KL(η) − ε
                var = max(s2 / s0 - mean * mean, 0.0)
                if f > 0:  # KL too large: η must grow
                    lo = u
                else:
                    hi = u
                slope = var / (eta * eta)
                step = u + f / slope if slope > 0 else np.nan
                if not (step > lo and step < hi):
                    step = 0.5 * (lo + hi)
                if abs(f) < tol:
                    fresh = True
                    break
                u = step
                if not hi - lo > 1e-15:
                    break
        eta = np.exp(u)
        if not fresh:
            for j in range(k):
                z[j] = np.divide(r[j], eta)
            _exp_jit(z, e, e_bits, ks, k)  # eq. 3
            s0 = 0.0
            sz = 0.0
            for j in range(k):
                s0 += e[j]
                sz += e[j] * z[j]
        for j in range(k):
            p[i, j] = np.divide(e[j], s0)
        eta_out[i] = eta * span
        kl_out[i] = max(sz / s0 - np.log(s0 / k), 0.0)


_WEIGHTS: list[Any] = []
_exp_jit: Any = None


def _compiled() -> Any:
    """The compiled weights loop (numba, cached on disk beside this module), or None where numba does not run
    (:mod:`.jit`)."""
    global _exp_jit
    if not _WEIGHTS:
        _exp_jit = jit.njit(_exp_loop)
        _WEIGHTS.append(jit.njit(_weights_loop))
    return _WEIGHTS[0]


def warm_up() -> bool:
    """Compile (or load from numba's cache) the loop now; True where numba runs."""
    if _compiled() is None:
        return False
    weights_batch(np.array([[0.0, -1.0]]), 0.5)
    return True
