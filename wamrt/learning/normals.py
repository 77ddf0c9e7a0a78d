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

The log in the tails is our own (:func:`_log`), not libm's: fdlibm's algorithm (e_log.c, Sun Microsystems
1993) with its published constants, in our code. s = 2^k·m with m ∈ [√2/2, √2) is read off the bits of s
(integer operations on an int64 view of float64 scratch), f = m − 1, u = f/(2 + f), and
ln s = k·ln2_hi − ((½f² − (u·(½f² + R(u²)) + k·ln2_lo)) − f), with ln 2 = ln2_hi + ln2_lo (k·ln2_hi exact) and
R(u²) = Lg1·u² + … + Lg7·u¹⁴ fdlibm's degree-14 even minimax polynomial. Its error is below 1 ulp: at most
0.59 ulp against 40-digit logs (1.1·10⁵ values of s), and never more than 1 ulp from ``math.log`` (10⁶ values
over the domain, the powers of two in it and its ends; 1.4 % differ by 1 ulp). Its inputs are always positive
normal floats, s ∈ [2⁻³³, 0.02425), so it has none of fdlibm's special cases (0, negative, subnormal, inf,
nan) nor its shortcut branches (k = 0, |f| < 2⁻²⁰, the form without ½f²): one formula, which vectorises.

Determinism: for a given Generator state the samples are fixed (the words do not depend on the chunking), and
the compiled (numba) and reference (numpy) paths compute the same float64 operations in the same order (no
fast-math, no fused multiply-add: every multiply and add is rounded on its own), so their float32 outputs are
bit-identical. Neither depends on libm: the only transcendental step, the log, is :func:`_log`, and the rest
(+, −, ×, ÷, √, int and float conversions) is correctly rounded IEEE float64. So the samples are the same, bit
for bit, on every machine with IEEE float64 arithmetic where nothing contracts a multiply and an add into an
FMA (numba without fast-math does not, nor do numpy's ufuncs).

Work is done in chunks of :data:`CHUNK` samples that stay in cache: per chunk, one Generator call for the
words, then (compiled) one vectorised pass computing the central formula for every element and a tail mask,
a compaction of the tail indices, and the tails: s gathered in one loop, then two vectorised loops (the
reduction of s on its bits; the log, √ and C/D), then the scatter into the output. The compiled path costs
about half of the Box–Muller of :func:`wamrt.learning.batch.standard_normal` per sample, half of it the
Generator's own words; the numpy reference path (about 90 array operations per chunk, 60 of them on the tail
elements, 34 in the log) is slower than that Box–Muller.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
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
# Our log (ln s in the tails, :func:`_log`), after fdlibm's e_log.c (Sun Microsystems, 1993), with its published
# constants: ln 2 = LN2_HI + LN2_LO, LN2_HI with 32 significant bits (k·LN2_HI exact for |k| < 2²¹), and
# R(z) = LG1·z + LG2·z² + … + LG7·z⁷, z = u², the minimax polynomial for (ln(1 + f) − 2u)/u, u = f/(2 + f),
# on u ∈ [0, 0.1716] (error ≤ 2⁻⁵⁸·⁴⁵).
LN2_HI = 6.93147180369123816490e-01  # 0x3FE62E42FEE00000
LN2_LO = 1.90821492927058770002e-10  # 0x3DEA39EF35793C76
LG1 = 6.666666666666735130e-01  # 0x3FE5555555555593
LG2 = 3.999999999940941908e-01  # 0x3FD999999997FA04
LG3 = 2.857142874366239149e-01  # 0x3FD2492494229359
LG4 = 2.222219843214978396e-01  # 0x3FCC71C51D8E78AF
LG5 = 1.818357216161805012e-01  # 0x3FC7466496CB03DE
LG6 = 1.531383769920937332e-01  # 0x3FC39A09D078C69F
LG7 = 1.479819860511658591e-01  # 0x3FC2F112DF3E5244
# s = 2^k·m, m ∈ [0.7071065, 1.4142132) (fdlibm's [√2/2, √2) on the high 32 bits), from the int64 bits x of s
# = 2^e·1.f: h = x + LOG_SHIFT carries into the exponent exactly when 1.f ≥ 1 + 0x6A09E·2⁻²⁰ = 1.4142132;
# k = (h ≫ 52) − 1023 (e, or e + 1 after a carry); and the bits of m, (h & FRACTION) + LOG_HALF, are those of
# 1.f (no carry) or of 1.f/2 (carry), exactly.
LOG_SHIFT = (0x3FF00000 - 0x3FE6A09E) << 32
LOG_HALF = 0x3FE6A09E << 32
FRACTION = (1 << 52) - 1
TINY = 2.0**-1022  # the least positive normal float64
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
    x = np.empty(m)  # s = ½ − |q|, then in place the reduced m of s = 2^k·m, then C(t)/D(t)
    xbits = x.view(np.int64)
    ek = np.empty(m)  # k, as a float64
    for k in range(m):
        q = (np.float64(bits[where[k]]) + 0.5) * SCALE
        x[k] = 0.5 - abs(q)
    for k in range(m):  # s = 2^k·m, m ∈ [√2/2, √2), on the bits (:func:`_log`): vectorised
        h = xbits[k] + LOG_SHIFT
        ek[k] = np.float64(np.int32(h >> 52)) - 1023.0  # via int32: converts vectorised
        xbits[k] = (h & FRACTION) + LOG_HALF
    for k in range(m):  # ln s (:func:`_log`, the same operations), then C(t)/D(t) into x: vectorised
        f = x[k] - 1.0
        u = np.divide(f, f + 2.0)
        u2 = u * u
        u4 = u2 * u2
        r = u4 * (LG2 + u4 * (LG4 + u4 * LG6)) + u2 * (LG1 + u4 * (LG3 + u4 * (LG5 + u4 * LG7)))
        half_f2 = 0.5 * f * f
        logs = ek[k] * LN2_HI - ((half_f2 - (u * (half_f2 + r) + ek[k] * LN2_LO)) - f)
        t = math.sqrt(-2.0 * logs)
        c = ((((C0 * t + C1) * t + C2) * t + C3) * t + C4) * t + C5
        d = (((D0 * t + D1) * t + D2) * t + D3) * t + 1.0
        x[k] = np.divide(c, d)
    for k in range(m):  # the scatter, apart so that the loop above stays contiguous: z < 0 is the lower tail's
        i = where[k]
        out[i] = np.float32(x[k] if bits[i] < 0 else -x[k])  # bits[i] < 0 ⇔ q < 0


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


def _log(s: np.ndarray) -> np.ndarray:
    """ln s in float64 (a new array) for positive normal floats *s* (no zeros, subnormals, inf or nan: not
    checked), within 1 ulp: fdlibm's algorithm, in the operations and order of :func:`_normals_loop`.

    s = 2^k·m, m ∈ [√2/2, √2), on the bits (constants LOG_SHIFT, FRACTION, LOG_HALF); f = m − 1, u = f/(2 + f),
    R = u⁴·(LG2 + u⁴·(LG4 + u⁴·LG6)) + u²·(LG1 + u⁴·(LG3 + u⁴·(LG5 + u⁴·LG7))), ½f² = (0.5·f)·f and
    ln s = k·LN2_HI − ((½f² − (u·(½f² + R) + k·LN2_LO)) − f)."""
    h = s.view(np.int64) + LOG_SHIFT
    k = (h >> 52).astype(np.float64)
    k -= 1023.0
    h &= FRACTION
    h += LOG_HALF
    f = h.view(np.float64)
    f -= 1.0
    u = f + 2.0
    np.divide(f, u, out=u)
    u2 = u * u
    u4 = u2 * u2
    r = u4 * LG6  # R, its two halves as in fdlibm (the even powers of u², then the odd)
    r += LG4
    r *= u4
    r += LG2
    r *= u4
    odd = u4 * LG7
    odd += LG5
    odd *= u4
    odd += LG3
    odd *= u4
    odd += LG1
    odd *= u2
    r += odd
    half_f2 = f * 0.5
    half_f2 *= f
    r += half_f2
    r *= u
    r += k * LN2_LO
    np.subtract(half_f2, r, out=r)
    r -= f
    k *= LN2_HI
    k -= r
    return k


def _tail(s: np.ndarray, lower: np.ndarray, log: Callable[[np.ndarray], np.ndarray] = _log) -> np.ndarray:
    """C(t)/D(t) where *lower*, else −C(t)/D(t), t = √(−2 ln s), for s = min(p, 1 − p) < P_LOW, in float64
    (ln s by :func:`_log`, for positive normal s, unless *log* says otherwise)."""
    t = log(s)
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
        st, lower = s[tails], p[tails] < 0.5
        normal = st >= TINY
        zt = np.empty_like(st)
        zt[normal] = _tail(st[normal], lower[normal])
        zt[~normal] = _tail(st[~normal], lower[~normal], np.log)  # p subnormal, 0 or < 0: beyond _log's domain
        z[tails] = zt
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
