"""The fast 16z/16zT codecs against references: a per-pixel port of OpenNI's encoder loop, and the previous
vectorised implementation (kept in ``wamrt.bench.oni`` as the benchmark's baseline), on many random frames."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from wamrt.bench.oni import legacy_decode_16z, legacy_decode_16zt, legacy_encode_16z, legacy_encode_16zt
from wamrt.drivers.skeleton.oni import OniError, OniReader, decode_16z, decode_16zt, encode_16z, encode_16zt


def openni_16z_stream(values: list[int]) -> bytes:
    """XnStreamCompressDepth16Z's loop over the values after the first, one value at a time (OpenNI 1.5,
    XnStreamCompression.cpp), with its one deviation here: when a final padding byte and a final run byte
    are both pending, OpenNI writes the padding first; that decodes right only if the padded delta is 0, so
    the run byte goes first otherwise."""
    out = bytearray()
    last = values[0]
    stage, char, zeros = 0, 0, 0
    for cur in values[1:]:
        diff = (last - cur + 0x8000) % 0x10000 - 0x8000  # (XnInt16)(nLastValue - nCurrValue)
        if abs(diff) <= 6:
            diff += 6
            if stage == 0:
                char, stage = diff << 4, 1
            else:
                char += diff
                if char == 0x66:
                    zeros += 1
                    if zeros == 15:
                        out.append(0xEF)
                        zeros = 0
                else:
                    if zeros:
                        out.append(0xE0 + zeros)
                        zeros = 0
                    out.append(char)
                stage = 0
        else:
            if zeros:
                out.append(0xE0 + zeros)
                zeros = 0
            if stage == 0:
                out.append(0xFF)
            else:
                out.append(char + 0x0F)
                stage = 0
            if abs(diff) <= 63:
                out.append(diff + 192)
            else:
                if cur >= 0x8000:
                    raise OniError(f"value {cur} needs an absolute escape")
                out += bytes([cur >> 8, cur & 0xFF])
        last = cur
    if stage and zeros and char != 0x60:
        out += bytes([0xE0 + zeros, char + 0x0D])
    else:
        if stage:
            out.append(char + 0x0D)
        if zeros:
            out.append(0xE0 + zeros)
    return bytes(out)


def _table_indices(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    table, indices = np.unique(a, return_inverse=True)
    return table, indices.astype(np.uint16)


def _outcome(fn, *args):  # type: ignore[no-untyped-def]
    try:
        return fn(*args)
    except OniError as exc:
        return f"OniError: {exc}"


def _random_frame(rng: np.random.Generator, n: int) -> np.ndarray:
    """Values exercising every token: runs of equal values (short, exactly 15 pairs, long), deltas at the
    nibble/escape boundaries (±6, ±7, ±63, ±64), large jumps, zeros, values near 0x7FFF/0x8000/0xFFFF."""
    kind = int(rng.integers(0, 7))
    if kind == 0:
        a = rng.integers(0, 65536, n)
    elif kind == 1:
        steps = rng.choice([0, 0, 0, 0, 1, -1, 6, -6, 7, -7, 63, -63, 64, -64, 300, -2000], n)
        a = np.cumsum(steps) + int(rng.integers(0, 65536))
    elif kind == 2:
        a = rng.choice([0, 1, 6, 7, 63, 64, 65535, 65529, 32767, 32768, 32704], n)
    elif kind == 3:  # runs of all lengths around the 15-pair run byte
        a = np.repeat(rng.integers(0, 40, n), rng.choice([1, 2, 3, 29, 30, 31, 32, 61, 100], n))[:n]
    elif kind == 4:  # depth-like: holes (0), surfaces, noise
        a = np.repeat(rng.choice([0, 0, 900, 1200, 4000, 70000], n), rng.integers(1, 35, n))[:n]
        a = a + rng.integers(0, 3, n) * (a > 0)
    elif kind == 5:
        a = np.repeat(rng.integers(0, 20000, n), rng.integers(1, 50, n))[:n] + rng.choice([0, 0, 1, -1, 7], n)
    else:
        a = np.zeros(n, dtype=np.int64)
        a[rng.integers(0, n, max(1, n // 50))] = rng.integers(1, 65536)
    return (np.asarray(a) % 65536).astype(np.uint16)


@settings(max_examples=300)
@given(hnp.arrays(np.uint16, st.integers(1, 300), elements=st.sampled_from([0, 1, 2, 6, 7, 12, 70, 32767, 65535])))
def test_16z_encoder_matches_openni_loop(a: np.ndarray) -> None:
    expected = _outcome(openni_16z_stream, a.tolist())
    got = _outcome(encode_16z, a)
    if isinstance(expected, str):
        assert isinstance(got, str) and "16z cannot encode value" in got
    else:
        assert got == int(a[0]).to_bytes(2, "little") + expected


@pytest.mark.parametrize("seed", range(4))
def test_16zt_encoder_matches_openni_loop_on_random_frames(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(150):
        a = _random_frame(rng, int(rng.integers(1, 600)))
        table, indices = _table_indices(a)
        if len(table) > 32768 and np.any(np.abs(np.diff(indices.astype(np.int64))) > 63):
            continue  # too many distinct values for 16zT (tested elsewhere)
        stream = _outcome(openni_16z_stream, indices.tolist())
        payload = _outcome(encode_16zt, a)
        if isinstance(stream, str):
            assert isinstance(payload, str)
            continue
        head = len(table).to_bytes(2, "little") + table.astype("<u2").tobytes() + int(indices[0]).to_bytes(2, "little")
        assert payload == head + stream


@pytest.mark.parametrize("seed", range(6))
def test_encoders_and_decoders_match_the_previous_implementation(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for _ in range(400):
        a = _random_frame(rng, int(rng.integers(1, 2500)))
        for encode, legacy, decode in (
            (encode_16zt, legacy_encode_16zt, decode_16zt),
            (encode_16z, legacy_encode_16z, decode_16z),
        ):
            expected = _outcome(legacy, a)
            got = _outcome(encode, a)
            assert got == expected
            if isinstance(got, bytes):
                assert np.array_equal(decode(got, len(a)), a)
                assert np.array_equal(decode(got), a)


def test_full_frames_match_the_previous_implementation() -> None:
    rng = np.random.default_rng(7)
    for k in range(6):
        a = _random_frame(rng, 640 * 480).reshape(480, 640) if k % 2 else _depth_like(rng)
        for encode, legacy, decode, legacy_decode in (
            (encode_16zt, legacy_encode_16zt, decode_16zt, legacy_decode_16zt),
            (encode_16z, legacy_encode_16z, decode_16z, legacy_decode_16z),
        ):
            expected = _outcome(legacy, a)
            payload = _outcome(encode, a)
            assert payload == expected
            if isinstance(payload, bytes):
                assert np.array_equal(decode(payload, a.size), legacy_decode(payload, a.size))
                assert np.array_equal(decode(payload, a.size), a.ravel())


def _depth_like(rng: np.random.Generator) -> np.ndarray:
    """A 640×480 frame of quantised depth levels with holes and noise (many pairs, runs and escapes)."""
    v, u = np.mgrid[0:480, 0:640]
    z = 3000.0 - 2.0 * u + 500.0 * (((u - 320) / 90) ** 2 + ((v - 260) / 160) ** 2 < 1)
    level = np.round(43.18 * 8 / (z / 1000) + rng.normal(0, 0.56, z.shape))
    depth = np.round(43.18 * 8 / level * 1000)
    depth[rng.random(z.shape) < 0.02] = 0
    depth[:, :40] = 0
    return depth.astype(np.uint16)


@settings(max_examples=300)
@given(st.binary(max_size=96), st.booleans())
def test_garbage_decodes_like_the_previous_implementation(data: bytes, table: bool) -> None:
    new, old = (decode_16zt, legacy_decode_16zt) if table else (decode_16z, legacy_decode_16z)
    expected = _outcome(old, data)
    got = _outcome(new, data)
    if isinstance(expected, str) or isinstance(got, str):
        assert isinstance(expected, str) and isinstance(got, str)
    else:
        assert np.array_equal(got, expected)


def test_escape_heavy_streams_decode_like_the_previous_implementation() -> None:
    rng = np.random.default_rng(3)
    tokens = [0x00, 0x66, 0x6F, 0xFF, 0xEF, 0xE0, 0xE3, 0xF5, 0x8F, 0x1D, 0x3F, 0x80, 0x7F, 0xC0, 0x5E]
    for _ in range(3000):
        data = bytes(rng.choice(tokens, int(rng.integers(0, 120))).astype(np.uint8))
        for new, old in ((decode_16z, legacy_decode_16z), (decode_16zt, legacy_decode_16zt)):
            expected, got = _outcome(old, data), _outcome(new, data)
            if isinstance(expected, str) or isinstance(got, str):
                assert isinstance(expected, str) and isinstance(got, str)
            else:
                assert np.array_equal(got, expected)


def test_real_recordings_decode_like_the_previous_implementation(kinect: Path, primesense: Path) -> None:
    for path in (kinect, primesense):
        with OniReader(path) as r:
            for f in r.frames(r.depth_node, decode=False):
                payload = bytes(f.data)  # type: ignore[arg-type]
                values = decode_16zt(payload, 640 * 480)
                assert np.array_equal(values, legacy_decode_16zt(payload, 640 * 480))
                assert encode_16zt(values) == payload


def test_decode_into_a_given_array() -> None:
    a = _depth_like(np.random.default_rng(1))
    out = np.zeros(a.size, np.uint16)
    assert decode_16zt(encode_16zt(a), a.size, out=out) is out
    assert np.array_equal(out, a.ravel())
    out16 = np.zeros(a.size, np.uint16)
    assert decode_16z(encode_16z(a), out=out16) is out16
    assert np.array_equal(out16, a.ravel())
    with pytest.raises(OniError, match="output array must be uint16"):
        decode_16zt(encode_16zt(a), out=np.zeros(a.size - 1, np.uint16))
    with pytest.raises(OniError, match="output array must be uint16"):
        decode_16z(encode_16z(a), out=np.zeros(a.size, np.int32))


def test_threads_coding_at_once_get_their_own_scratch_memory() -> None:
    rng = np.random.default_rng(5)
    frames = [_depth_like(rng) for _ in range(6)]
    frames[1][::7] = 0  # more escapes
    frames[2][100:300] = 1234  # long runs
    expected = [(legacy_encode_16zt(f), f.ravel()) for f in frames]
    errors: list[str] = []

    def work(offset: int) -> None:
        for i in range(12):
            payload, values = expected[(i + offset) % len(expected)]
            if encode_16zt(values) != payload or not np.array_equal(decode_16zt(payload, values.size), values):
                errors.append(f"thread {offset}, frame {i}")

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
