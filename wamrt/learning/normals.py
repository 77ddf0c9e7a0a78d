"""Fast float32 standard normal samples: one 32-bit uniform per sample through the inverse normal CDF.

:func:`standard_normal_f32` returns z = Φ⁻¹(p) for p uniform on (0, 1), where Φ is the standard normal CDF, so z
is standard normal. Φ⁻¹ is P. J. Acklam's rational approximation (2000; relative error below 1.15·10⁻⁹ on all
of (0, 1)), in two regions, with q = p − ½:

* central, |q| ≤ 0.47575 (p ∈ [0.02425, 0.97575]), r = q²: z = q·A(r)/B(r), A and B of degree 5, B(0) = 1;
* tails, s = min(p, 1 − p) = ½ − |q| < 0.02425 (4.85 % of the draws): t = √(−2 ln s), z = ±C(t)/D(t)
  (C/D < 0: + in the lower tail, − in the upper), C of degree 5 and D of degree 4, D(0) = 1.

The polynomials are evaluated by Horner's rule in float64 and z is rounded to float32 once, so each sample is
within one float32 ulp of the correctly rounded Φ⁻¹(p) (1.15·10⁻⁹ is about 1/50 of a float32 ulp: all but a
few per cent are the correctly rounded value). No rejection: each output takes exactly one uniform.

Uniforms: n samples take ⌈n/2⌉ 64-bit words from the Generator passed in, in order — its bit generator's
``next_uint64``, i.e. ``rng.integers(0, 2**64, dtype=np.uint64)`` (the same words as
``rng.bit_generator.random_raw()`` for the 64-bit bit generators, which is what is called for those: PCG64,
PCG64DXSM, SFC64, Philox). Word w gives two samples, from its low 32 bits and then its high 32 bits (the high
half of the last word of an odd n is unused). A 32-bit half read as a signed integer j ∈ [−2³¹, 2³¹) gives
q = (j + ½)·2⁻³², exact in float64: p = q + ½ is uniform on the 2³² midpoints (k + ½)·2⁻³² of (0, 1), never 0
or 1, and ½ − |q| = min(p, 1 − p) is exact too. The tails are j ≥ TAIL_J or j < −TAIL_J (the same as
|q| > 0.47575). Tail truncation: |z| ≤ −Φ⁻¹(2⁻³³) ≈ 6.338, where P(|Z| > 6.338) = 2⁻³², one uniform step
(24-bit uniforms would stop at 5.42). The output is exactly symmetric: j and −1 − j give z and −z, bit for bit.

Determinism: for a given Generator state the samples are fixed (the words do not depend on the chunking), and
the compiled (numba) and reference (numpy) paths compute the same float64 operations in the same order (no
fast-math, no fused multiply-add), so their float32 outputs are bit-identical. The only machine-dependent
step is the float64 log in the tails (libm's ``log`` in the compiled path; numpy's ``log``, which is libm's
except where numpy ships its own AVX-512 loop, in the reference): a last-ulp difference between two log
implementations changes the float32 result only if z lies within ~10⁻¹⁶ (relative) of a float32 rounding
boundary, which practically never happens.

Work is done in chunks of :data:`CHUNK` samples that stay in cache: per chunk, one Generator call for the
words, then (compiled) one vectorised pass computing the central formula for every element and a tail mask,
a compaction of the tail indices, and the tails (the logs in one loop, the rest in another). The compiled
path costs about half of the Box–Muller of :func:`wamrt.learning.batch.standard_normal` per sample, half of it
the Generator's own words; the numpy reference path (about 25 array operations per chunk) is slower than that
Box–Muller.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from . import jit

Engine = Literal["auto", "numba", "numpy"]

CHUNK = 32768  # samples per chunk (even): 128 KiB of words, 128 KiB of output, ~160 KiB of scratch (L2)

# Acklam's published coefficients, highest power first: A(r) = ((((A0 r + A1) r + A2) r + A3) r + A4) r + A5, ...
A0, A1, A2, A3, A4, A5 = (
    -3.969683028665376e01,
    2.209460984245205e02,
    -2.759285104469687e02,
    1.383577518672690e02,
    -3.066479806614716e01,
    2.506628277459239e00,
)
B0, B1, B2, B3, B4 = (
    -5.447609879822406e01,
    1.615858368580409e02,
    -1.556989798598866e02,
    6.680131188771972e01,
    -1.328068155288572e01,
)
C0, C1, C2, C3, C4, C5 = (
    -7.784894002430293e-03,
    -3.223964580411365e-01,
    -2.400758277161838e00,
    -2.549732539343734e00,
    4.374664141464968e00,
    2.938163982698783e00,
)
D0, D1, D2, D3 = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)
P_LOW = 0.02425  # the tails: min(p, 1 − p) < P_LOW
Q_TAIL = 0.5 - P_LOW  # ... i.e. |q| > Q_TAIL
SCALE = 2.0**-32  # q = (j + ½)·SCALE
TAIL_J = math.ceil(Q_TAIL / SCALE - 0.5)  # |q| > Q_TAIL ⇔ j ≥ TAIL_J or j < −TAIL_J (j + ½ > Q_TAIL·2³² ⇔ ...)

_RAW64 = (np.random.PCG64, np.random.PCG64DXSM, np.random.SFC64, np.random.Philox)  # random_raw is next_uint64


def _normals_loop(bits: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled by numba
    """out[i] = Φ⁻¹ of the uniform of the int32 ``bits[i]``, in float32, for i < len(out) (the compiled path).

    ``np.divide``, not ``/``: numba's ``/`` checks for a zero divisor, which stops the loop vectorising."""
    n = out.shape[0]
    blocks = (n + 7) // 8
    tail = np.zeros(8 * blocks, dtype=np.uint8)
    for i in range(n):  # the central formula for every element, and the tail mask: one vectorised loop
        j = bits[i]
        q = (np.float64(j) + 0.5) * SCALE
        r = q * q
        a = ((((A0 * r + A1) * r + A2) * r + A3) * r + A4) * r + A5
        b = ((((B0 * r + B1) * r + B2) * r + B3) * r + B4) * r + 1.0
        out[i] = np.float32(np.divide(a * q, b))
        tail[i] = (j >= TAIL_J) | (j < -TAIL_J)
    words = tail.view(np.uint64)  # 8 flags at a time: about 2/3 of the blocks have no tail element
    where = np.empty(n, dtype=np.int32)
    m = 0
    for k in range(blocks):
        if words[k] != 0:
            for i in range(8 * k, 8 * k + 8):
                where[m] = i
                m += tail[i]
    logs = np.empty(m)
    for k in range(m):  # libm's log, the only call: apart, so the loop below vectorises
        q = (np.float64(bits[where[k]]) + 0.5) * SCALE
        logs[k] = math.log(0.5 - abs(q))
    for k in range(m):
        i = where[k]
        q = (np.float64(bits[i]) + 0.5) * SCALE
        t = math.sqrt(-2.0 * logs[k])
        c = ((((C0 * t + C1) * t + C2) * t + C3) * t + C4) * t + C5
        d = (((D0 * t + D1) * t + D2) * t + D3) * t + 1.0
        z = np.divide(c, d)
        out[i] = np.float32(z if q < 0.0 else -z)


def _sfc64_loop(state: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled by numba
    """The next ``len(out)`` words of SFC64 (C. Doty-Humphrey's small fast chaotic generator, numpy's
    ``SFC64``) from ``state`` = (a, b, c, counter), advanced in place: numpy's ``random_raw``, bit for bit.

    Per word: w = a + b + counter; counter += 1; a = b ⊕ (b ≫ 11); b = c + (c ≪ 3); c = (c ⋘ 24) + w.
    Every constant is a uint64 so that numba keeps the arithmetic in 64-bit unsigned integers (mod 2⁶⁴)."""
    a, b, c, count = state[0], state[1], state[2], state[3]
    one, s3, s11, s24, s40 = np.uint64(1), np.uint64(3), np.uint64(11), np.uint64(24), np.uint64(40)
    for i in range(out.shape[0]):
        w = a + b + count
        count += one
        a = b ^ (b >> s11)
        b = c + (c << s3)
        c = ((c << s24) | (c >> s40)) + w
        out[i] = w
    state[0], state[1], state[2], state[3] = a, b, c, count


_COMPILED: list[Any] = []
_SFC64: list[Any] = []


def _compiled_sfc64() -> Any:
    """The compiled SFC64 loop, or None where numba does not run (:mod:`.jit`)."""
    if not _SFC64:
        _SFC64.append(jit.njit(_sfc64_loop))
    return _SFC64[0]


def _compiled() -> Any:
    """The compiled loop (numba, cached on disk beside this module), or None where numba does not run
    (:mod:`.jit`)."""
    if not _COMPILED:
        _COMPILED.append(jit.njit(_normals_loop))
    return _COMPILED[0]


def _horner(x: np.ndarray, coefs: tuple[float, ...]) -> np.ndarray:
    """((c0·x + c1)·x + …)·x + c_last in float64 (a new array), in the compiled loop's order."""
    acc = x * coefs[0]
    for coef in coefs[1:-1]:
        acc += coef
        acc *= x
    acc += coefs[-1]
    return acc


def _central(q: np.ndarray) -> np.ndarray:
    """q·A(q²)/B(q²) in float64: the operations of :func:`_normals_loop`, in its order."""
    r = q * q
    a = _horner(r, (A0, A1, A2, A3, A4, A5))
    b = _horner(r, (B0, B1, B2, B3, B4, 1.0))
    a *= q
    a /= b
    return a


def _tail(s: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """C(t)/D(t) where *lower*, else −C(t)/D(t), t = √(−2 ln s), for s = min(p, 1 − p) < P_LOW, in float64."""
    t = np.log(s)
    t *= -2.0
    np.sqrt(t, out=t)
    c = _horner(t, (C0, C1, C2, C3, C4, C5))
    c /= _horner(t, (D0, D1, D2, D3, 1.0))
    return np.where(lower, c, -c)


def _normals_numpy(bits: np.ndarray, out: np.ndarray) -> None:
    """The reference path of :func:`_normals_loop`: the same float64 operations, in numpy."""
    bits = bits[: out.shape[0]]
    q = bits.astype(np.float64)
    q += 0.5
    q *= SCALE
    z = _central(q)
    tails = np.flatnonzero((bits >= TAIL_J) | (bits < -TAIL_J))
    qt = q[tails]
    z[tails] = _tail(0.5 - np.abs(qt), qt < 0.0)
    out[:] = z  # rounds to float32, to nearest


def quantile(p: ArrayLike) -> np.ndarray:
    """The approximation of Φ⁻¹(p) the samples use, in float64 before rounding, for p in (0, 1) (−inf at 0, inf
    at 1, nan outside). The samplers get min(p, 1 − p) exactly from q; here 1 − p rounds for p near 1."""
    p = np.asarray(p, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = _central(p - 0.5)
        s = np.minimum(p, 1.0 - p)
        tails = s < P_LOW
        z[tails] = _tail(s[tails], p[tails] < 0.5)
    z[p == 0.0], z[p == 1.0] = -np.inf, np.inf
    z[(p < 0.0) | (p > 1.0) | np.isnan(p)] = np.nan
    return z


def words(rng: np.random.Generator, n: int, engine: Engine = "numpy") -> np.ndarray:
    """The next *n* 64-bit words of *rng*'s bit generator (``next_uint64``), as uint64.

    With *engine* "auto" or "numba", an SFC64 generator's words come from the compiled loop (about 1 ns per word
    where ``random_raw`` takes 3-4 ns on the development machine): the same words, and *rng* is left in the same
    state as ``random_raw`` leaves it (its buffered 32-bit half, if any, untouched as ``random_raw`` leaves it)."""
    bits = rng.bit_generator
    if type(bits) is np.random.SFC64 and engine != "numpy" and (loop := _compiled_sfc64()) is not None:
        full = bits.state
        state = np.array(full["state"]["state"], dtype=np.uint64)
        out = np.empty(n, dtype=np.uint64)
        loop(state, out)
        full["state"]["state"] = state
        bits.state = full
        return out
    if type(bits) in _RAW64:
        return bits.random_raw(n)  # the same words, without integers()' ~15 µs per call
    return rng.integers(0, 2**64, size=n, dtype=np.uint64)


def _halves(w: np.ndarray) -> np.ndarray:
    """The 32-bit halves of the words *w* as int32, each word's low half first, on either byte order."""
    if sys.byteorder == "big":
        w = (w << np.uint64(32)) | (w >> np.uint64(32))
    return w.view(np.int32)


def standard_normal_f32(rng: np.random.Generator, shape: int | tuple[int, ...], engine: Engine = "auto") -> np.ndarray:
    """Standard normal samples of *shape*, a new C-contiguous float32 array, from *rng* (module docstring:
    Acklam's inverse CDF of one 32-bit uniform per sample; n samples take ⌈n/2⌉ 64-bit words of *rng*).

    *engine*: "numba" (the compiled loop; RuntimeError where numba does not run), "numpy" (the reference) or
    "auto" (numba where it runs, :mod:`.jit`); all give the same numbers, bit for bit.
    """
    if engine not in ("auto", "numba", "numpy"):
        raise ValueError(f"standard_normal_f32: unknown engine {engine!r}")
    out = np.empty(shape, dtype=np.float32)  # validates the shape
    kernel = _compiled() if engine != "numpy" else None
    if kernel is None:
        if engine == "numba":
            raise RuntimeError("standard_normal_f32(engine='numba'): numba does not run in this process")
        kernel = _normals_numpy
    flat = out.reshape(-1)
    n = flat.shape[0]
    for start in range(0, n, CHUNK):
        m = min(CHUNK, n - start)
        kernel(_halves(words(rng, (m + 1) // 2, engine)), flat[start : start + m])
    return out


def warm_up() -> bool:
    """Compile (or load from numba's cache) the loop now; True where numba runs."""
    kernel = _compiled()
    if kernel is None:
        return False
    kernel(np.array([0, TAIL_J], dtype=np.int32), np.empty(2, dtype=np.float32))
    _compiled_sfc64()(np.zeros(4, dtype=np.uint64), np.empty(1, dtype=np.uint64))
    return True
