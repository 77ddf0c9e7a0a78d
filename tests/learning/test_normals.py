"""wamrt.learning.normals: float32 standard normals by Acklam's inverse CDF, compiled and reference paths."""

from __future__ import annotations

import decimal
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import special, stats

from wamrt.learning import jit, normals
from wamrt.learning.normals import CHUNK, TAIL_J, standard_normal_f32

needs_numba = pytest.mark.skipif(jit.numba_module() is None, reason="numba does not run here")

SHAPES = [(0,), (1,), (2,), (7,), (3, 0, 5), (4, 20, 30), (CHUNK - 1,), (CHUNK + 3,), (2 * CHUNK + 1,), (5, 999, 13)]


def ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float32 ulps between a and b (same sign: no z is 0)."""
    assert np.all(np.signbit(a) == np.signbit(b))
    return np.abs(a.view(np.int32).astype(np.int64) - b.view(np.int32).astype(np.int64))


def exact(bits: np.ndarray) -> np.ndarray:
    """Φ⁻¹ of the uniform of each int32 half-word, correctly rounded to float32 (scipy's ndtri, float64)."""
    p = (bits.astype(np.float64) + 2.0**31 + 0.5) * 2.0**-32  # exact
    return special.ndtri(p).astype(np.float32)


def edge_bits() -> np.ndarray:
    j = [-(2**31), -(2**31) + 1, -TAIL_J - 1, -TAIL_J, -TAIL_J + 1, -2, -1, 0, 1, TAIL_J - 1, TAIL_J, TAIL_J + 1]
    return np.array([*j, 2**31 - 2, 2**31 - 1], dtype=np.int32)


@pytest.fixture(scope="module")
def compiled():
    if jit.numba_module() is None:
        pytest.skip("numba does not run here")
    normals.warm_up()
    return normals._compiled()


@needs_numba
@pytest.mark.parametrize("shape", SHAPES)
def test_engines_bit_identical(shape: tuple[int, ...]):
    a = standard_normal_f32(np.random.default_rng(11), shape, engine="numba")
    b = standard_normal_f32(np.random.default_rng(11), shape, engine="numpy")
    assert a.shape == b.shape == shape and a.dtype == b.dtype == np.float32 and a.flags.c_contiguous
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    assert np.all(np.isfinite(a))


def test_kernel_paths_agree_on_every_kind_of_word(compiled):
    rng = np.random.default_rng(5)
    bits = np.concatenate([edge_bits(), rng.integers(-(2**31), 2**31, 300_001, dtype=np.int64).astype(np.int32)])
    tails = rng.integers(TAIL_J, 2**31, 20_000)  # many tail words, both tails
    bits = np.concatenate([bits, tails.astype(np.int32), (-1 - tails).astype(np.int32)])
    a, b = np.empty(len(bits), np.float32), np.empty(len(bits), np.float32)
    compiled(bits, a)
    normals._normals_numpy(bits, b)
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    short = np.empty(5, np.float32)  # out shorter than bits: only len(out) are read
    compiled(bits, short)
    assert np.array_equal(short, a[:5])


def tail_s(j: np.ndarray) -> np.ndarray:
    """s = ½ − |q| = min(p, 1 − p) of int32 tail half-words j, exactly as the samplers compute it."""
    return 0.5 - np.abs((j.astype(np.float64) + 0.5) * normals.SCALE)


def log_domain_values() -> np.ndarray:
    """Values of s over the log's domain [2⁻³³, P_LOW): its ends, the powers of two in it and their neighbours,
    both sides of the reduction's threshold (1.f = 1.4142132), log-uniform and uniform values, and the s of
    random tail words."""
    rng = np.random.default_rng(12)
    lo, hi = 2.0**-33, normals.P_LOW
    p2 = 2.0 ** np.arange(-33, -5)
    root2 = p2 * (1.0 + 0x6A09E * 2.0**-20)
    ends = tail_s(np.array([2**31 - 1, 2**31 - 2, TAIL_J, TAIL_J + 1]))
    parts = [[lo, np.nextafter(lo, 1), np.nextafter(hi, 0)], ends, p2, np.nextafter(p2, 0), np.nextafter(p2, 1)]
    parts += [root2, np.nextafter(root2, 0), root2 * (1 + 1e-7), root2 * (1 - 1e-7), np.sqrt(0.5) * p2]
    parts += [np.exp(rng.uniform(np.log(lo), np.log(hi), 400_000)), rng.uniform(lo, hi, 100_000)]
    parts += [tail_s(rng.integers(TAIL_J, 2**31, 200_000))]
    s = np.concatenate(parts)
    return s[(s >= lo) & (s < hi)]


def test_log_domain():
    """The samplers' log only ever sees positive normal floats in [2⁻³³, P_LOW): _log has no special cases."""
    s = tail_s(np.array([2**31 - 1, TAIL_J, -TAIL_J - 1, -(2**31)]))
    assert s[0] == s[3] == 2.0**-33 and s[1] == s[2] < normals.P_LOW and s[1] == np.max(s)
    assert tail_s(np.array([TAIL_J - 1]))[0] >= normals.P_LOW  # TAIL_J - 1 is central
    assert np.all(s >= np.finfo(np.float64).tiny)


def test_log_within_one_ulp_of_math_log():
    s = log_domain_values()
    assert len(s) > 700_000
    mine, ref = normals._log(s), np.array([math.log(x) for x in s.tolist()])
    d = np.abs(mine.view(np.int64) - ref.view(np.int64))  # same sign (all negative): ulps apart
    assert d.max() <= 1
    assert np.mean(d == 0) > 0.95  # both are nearly always the correctly rounded value


def test_log_error_below_one_ulp():
    """Against 40-digit logs (decimal), on a sample: below 1 ulp, so within 1 ulp of the correctly rounded log."""
    s = log_domain_values()
    s = np.concatenate([s[:200], np.random.default_rng(13).choice(s, 3000)])
    decimal.getcontext().prec = 40
    err = [
        abs(decimal.Decimal(float(y)) - decimal.Decimal(x).ln())
        for x, y in zip(s.tolist(), normals._log(s), strict=True)
    ]
    ulp = [math.ulp(math.log(x)) for x in s.tolist()]
    assert max(float(e) / u for e, u in zip(err, ulp, strict=True)) < 0.75  # fdlibm's log: < 1 ulp (0.59 seen)


def test_log_pieces_match_fdlibm_constants():
    """The published bit patterns of fdlibm's constants, and the reduction's m ∈ [0.7071065, 1.4142132)."""
    bits = np.array([normals.LN2_HI, normals.LN2_LO, *(getattr(normals, f"LG{i}") for i in range(1, 8))])
    assert [f"{b:016X}" for b in bits.view(np.uint64).tolist()] == [
        "3FE62E42FEE00000", "3DEA39EF35793C76", "3FE5555555555593", "3FD999999997FA04", "3FD2492494229359",
        "3FCC71C51D8E78AF", "3FC7466496CB03DE", "3FC39A09D078C69F", "3FC2F112DF3E5244",
    ]  # fmt: skip
    s = log_domain_values()
    h = s.view(np.int64) + normals.LOG_SHIFT
    m = ((h & normals.FRACTION) + normals.LOG_HALF).view(np.float64)
    k = (h >> 52) - 1023
    assert np.array_equal(np.ldexp(m, k), s)  # s = 2^k·m exactly
    assert m.min() >= 0.7071065 and m.max() < 1.4142132 and k.min() == -33 and k.max() == -5


def test_tail_paths_bit_identical(compiled):
    """Tail words only (every element takes the log): compiled and reference give the same bits, for lengths
    that leave every remainder of the vectorised loops."""
    rng = np.random.default_rng(14)
    j = np.concatenate(
        [np.arange(TAIL_J, TAIL_J + 50_000), np.arange(2**31 - 50_000, 2**31), rng.integers(TAIL_J, 2**31, 400_000)]
    )
    bits = np.concatenate([j, -1 - j]).astype(np.int32)
    rng.shuffle(bits)
    for n in (*range(1, 20), 1001, len(bits)):
        a, b = np.empty(n, np.float32), np.empty(n, np.float32)
        compiled(bits, a)
        normals._normals_numpy(bits, b)
        assert np.array_equal(a.view(np.uint32), b.view(np.uint32)), n
    assert ulps(a, exact(bits)).max() <= 1


def test_default_engine_is_numba_where_it_runs():
    a = standard_normal_f32(np.random.default_rng(3), (1000,))
    b = standard_normal_f32(np.random.default_rng(3), (1000,), engine="numba" if normals.warm_up() else "numpy")
    assert np.array_equal(a, b)


def test_within_one_ulp_of_the_exact_quantile():
    rng = np.random.default_rng(8)
    bits = np.concatenate([edge_bits(), rng.integers(-(2**31), 2**31, 1_000_000, dtype=np.int64).astype(np.int32)])
    z = np.empty(len(bits), np.float32)
    normals._normals_numpy(bits, z)
    d = ulps(z, exact(bits))
    assert d.max() <= 1
    assert np.mean(d == 0) > 0.95  # Acklam's 1.15e-9 is ~1/50 float32 ulp: nearly all are correctly rounded
    assert z[0] == pytest.approx(-6.33796, abs=1e-5) and z[len(edge_bits()) - 1] == -z[0]  # the truncation


def test_tail_threshold_matches_q():
    q = (np.array([TAIL_J - 1, TAIL_J], dtype=np.float64) + 0.5) * normals.SCALE
    assert q[0] <= normals.Q_TAIL < q[1]
    z = np.empty(2, np.float32)
    normals._normals_numpy(np.array([TAIL_J - 1, TAIL_J], dtype=np.int32), z)
    assert ulps(z, exact(np.array([TAIL_J - 1, TAIL_J], dtype=np.int32))).max() <= 1
    assert 1.97 < z[0] <= z[1] < 1.98  # continuous and non-decreasing across the region boundary


def test_exactly_symmetric():
    j = np.random.default_rng(2).integers(-(2**31), 2**31, 100_000, dtype=np.int64).astype(np.int32)
    j = np.concatenate([j, edge_bits()])
    a, b = np.empty(len(j), np.float32), np.empty(len(j), np.float32)
    normals._normals_numpy(j, a)
    normals._normals_numpy(-1 - j, b)
    assert np.array_equal(a, -b)


def test_monotone_in_the_uniform():
    j = np.sort(np.random.default_rng(4).integers(-(2**31), 2**31, 200_000, dtype=np.int64)).astype(np.int32)
    z = np.empty(len(j), np.float32)
    normals._normals_numpy(j, z)
    assert np.all(np.diff(z) >= 0)


def test_quantile_against_ndtri():
    tiny = np.logspace(-12, np.log10(0.49), 30_001)
    p = np.concatenate([tiny, 1.0 - tiny, np.linspace(1e-9, 1 - 1e-9, 200_000), [2.0**-33, 1 - 2.0**-33]])
    p = p[p != 0.5]
    z, ref = normals.quantile(p), special.ndtri(p)
    assert np.max(np.abs(z - ref) / np.abs(ref)) < 1.2e-9  # Acklam's bound is 1.15e-9
    assert np.array_equal(normals.quantile([0.0, 1.0, 0.5]), [-np.inf, np.inf, 0.0])
    assert np.all(np.isnan(normals.quantile([-0.1, 1.1, np.nan])))
    sub = normals.quantile([5e-324, 1e-310, 1 - 2.0**-53])  # s below _log's domain: numpy's log there
    assert np.allclose(sub, special.ndtri([5e-324, 1e-310, 1 - 2.0**-53]), rtol=1e-8)


def test_same_seed_same_numbers_other_seed_other_numbers():
    a = standard_normal_f32(np.random.default_rng(123), (50, 40))
    b = standard_normal_f32(np.random.default_rng(123), (50, 40))
    c = standard_normal_f32(np.random.default_rng(124), (50, 40))
    assert np.array_equal(a, b)
    assert np.mean(a != c) > 0.999
    assert np.mean(a[:25] != a[25:]) > 0.999  # successive draws differ too


def test_words_consumed_and_chunking_invariant():
    n1, n2 = 2 * CHUNK + 6, 1001  # n1 even: the second call starts on a fresh word
    one = np.random.default_rng(9)
    whole = standard_normal_f32(one, (n1 + n2,))
    two = np.random.default_rng(9)
    parts = np.concatenate([standard_normal_f32(two, (n1,)), standard_normal_f32(two, (n2,))])
    assert np.array_equal(whole, parts)
    ref = np.random.default_rng(9).bit_generator.random_raw((n1 + n2 + 1) // 2 + 1)
    assert one.bit_generator.random_raw() == ref[-1]  # exactly ⌈n/2⌉ words were drawn
    assert standard_normal_f32(np.random.default_rng(9), (0,)).shape == (0,)


def test_word_halves_low_first():
    w = np.random.default_rng(6).bit_generator.random_raw(3)
    z = standard_normal_f32(np.random.default_rng(6), (5,), engine="numpy")
    lo_hi = np.array([[x & 0xFFFFFFFF, x >> 32] for x in w.tolist()], dtype=np.uint64).reshape(-1)[:5]
    bits = lo_hi.astype(np.uint32).view(np.int32)
    assert ulps(z, exact(bits)).max() <= 1
    ref = np.empty(5, np.float32)
    normals._normals_numpy(bits, ref)
    assert np.array_equal(z, ref)


@pytest.mark.parametrize("bitgen", [np.random.PCG64, np.random.PCG64DXSM, np.random.SFC64, np.random.Philox])
def test_raw_words_are_next_uint64(bitgen):
    a = normals.words(np.random.Generator(bitgen(17)), 9)
    b = np.random.Generator(bitgen(17)).integers(0, 2**64, size=9, dtype=np.uint64)
    assert a.dtype == np.uint64 and np.array_equal(a, b)


def test_any_bit_generator():
    ref = np.random.Generator(np.random.MT19937(1)).integers(0, 2**64, 4, np.uint64)
    assert np.array_equal(normals.words(np.random.Generator(np.random.MT19937(1)), 4), ref)  # 32-bit: two per word
    z = standard_normal_f32(np.random.Generator(np.random.MT19937(1)), (20_001,))
    assert np.array_equal(z, standard_normal_f32(np.random.Generator(np.random.MT19937(1)), (20_001,), "numpy"))
    assert abs(z.mean()) < 0.05 and abs(z.std() - 1.0) < 0.05


def test_distribution():
    n = 2_000_000
    z = standard_normal_f32(np.random.default_rng(2025), (n,)).astype(np.float64)
    se = 1.0 / np.sqrt(n)
    assert abs(z.mean()) < 5 * se
    assert abs(z.std() - 1.0) < 5 * se / np.sqrt(2.0)
    for x in (1.0, 1.96, 3.0, 4.0):
        for frac in (np.mean(z > x), np.mean(z < -x)):
            p = special.ndtr(-x)  # 0.1587, 0.025, 0.00135, 3.2e-5
            assert abs(frac - p) < 5 * np.sqrt(p * (1 - p) / n), (x, frac, p)
    assert stats.kstest(z[:500_000], "norm").pvalue > 1e-3
    assert np.abs(z).max() <= 6.338
    assert abs(stats.skew(z)) < 5 * np.sqrt(6 / n) and abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / n)


def test_shapes_and_errors():
    rng = np.random.default_rng(0)
    assert standard_normal_f32(rng, 5).shape == (5,)
    assert standard_normal_f32(rng, ()).shape == ()
    with pytest.raises(ValueError):
        standard_normal_f32(rng, (-1, 2))
    with pytest.raises(ValueError):
        standard_normal_f32(rng, (3,), engine="cuda")  # type: ignore[arg-type]


@needs_numba
def test_no_jit_process_gives_the_same_numbers(tmp_path):
    path = tmp_path / "z.npy"
    code = (
        "import sys, numpy as np, pytest; from wamrt.learning import jit, normals;"
        "assert jit.numba_module() is None and normals._compiled() is None and not normals.warm_up();"
        "z = normals.standard_normal_f32(np.random.default_rng(77), (3, 2 * normals.CHUNK + 5, 2));"
        "np.save(sys.argv[1], z);"
        "pytest.raises(RuntimeError, normals.standard_normal_f32, np.random.default_rng(1), (2,), 'numba')"
    )
    env = {"WAMRT_NO_JIT": "1", "PATH": "/usr/bin:/bin"}
    r = subprocess.run([sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    mine = standard_normal_f32(np.random.default_rng(77), (3, 2 * CHUNK + 5, 2), engine="numba")
    assert np.array_equal(np.load(path).view(np.uint32), mine.view(np.uint32))


@needs_numba
@pytest.mark.parametrize("seed", [0, 5, [3, 1, 4]])
def test_compiled_sfc64_words_are_numpys(seed):
    """The compiled SFC64 gives numpy's SFC64 words and leaves the generator where random_raw leaves it."""
    mine, ref = (np.random.Generator(np.random.SFC64(seed)) for _ in range(2))
    mine.random(), ref.random()  # a float draw first: the state has moved on from the seed
    for n in (1, 7, 1000, 0, 3):
        assert np.array_equal(normals.words(mine, n, "numba"), ref.bit_generator.random_raw(n))
    assert mine.integers(0, 2**64, 5, np.uint64).tolist() == ref.integers(0, 2**64, 5, np.uint64).tolist()
    assert mine.random() == ref.random()


@needs_numba
def test_sfc64_normals_compiled_equal_reference_and_continue_the_stream():
    shape = (3, CHUNK + 11)
    a, b = (np.random.Generator(np.random.SFC64(21)) for _ in range(2))
    assert np.array_equal(standard_normal_f32(a, shape, "numba"), standard_normal_f32(b, shape, "numpy"))
    assert np.array_equal(standard_normal_f32(a, (9,), "auto"), standard_normal_f32(b, (9,), "numpy"))
    assert a.random() == b.random()


def test_sfc64_words_cross_check_a_hand_step():
    """SFC64's step (w = a + b + counter; a = b ^ b >> 11; b = c + (c << 3); c = rotl(c, 24) + w) in Python
    integers from numpy's own state gives numpy's next word."""
    bits = np.random.SFC64(8)
    a, b, c, count = (int(x) for x in bits.state["state"]["state"])
    mask = 2**64 - 1
    expected = []
    for _ in range(4):
        w = (a + b + count) & mask
        count += 1
        a, b, c = b ^ (b >> 11), (c + (c << 3)) & mask, ((((c << 24) | (c >> 40)) & mask) + w) & mask
        expected.append(w)
    assert bits.random_raw(4).tolist() == expected
