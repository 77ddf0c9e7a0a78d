"""Frame codecs of .oni recordings (openni.md §1.6–1.7), vectorised with numpy.

Depth: uncompressed, 16z (``16zP``) and 16z with an embedded value table (``16zT``), decode and encode;
the PS1080 device's "PS compressed" nibble format (decode only: it never appears in files, but raw USB
dumps use it); Im8z (8-bit gray) decode; JPEG decode through Pillow when it is installed.

The 16z stream is a sequence of variable-length tokens (1 to 3 bytes), so where each token starts is
inherently sequential. The decoder finds the starts without a per-byte Python loop: only bytes that would
open a multi-byte token (an escape lead: low nibble 0xF or 0xFF) can swallow their successors, so the
recurrence is solved over those few positions (a Jacobi iteration that converges in as many steps as the
longest chain of adjacent leads, with an exact sequential pass over the leads as fallback). The tokens then
become "operations" (delta, absolute value, run) whose running values come from one ``cumsum``.
"""

from __future__ import annotations

import io

import numpy as np

from .errors import OniError
from .format import CODEC_16Z, CODEC_16ZT, CODEC_NONE

_JACOBI_STEPS = 16

# ----------------------------------------------------------------------------------------------------------
# Uncompressed


def decode_uncompressed(payload: bytes, count: int | None = None, dtype: np.dtype | type = np.uint16) -> np.ndarray:
    """Little-endian values of *dtype* (*count* of them, if given), as a copy independent of *payload*."""
    dt = np.dtype(dtype).newbyteorder("<")
    if count is None:
        if len(payload) % dt.itemsize:
            raise OniError(
                f"uncompressed frame of {len(payload)} bytes is not a whole number of {dt.itemsize}-byte values"
            )
        count = len(payload) // dt.itemsize
    need = count * dt.itemsize
    if len(payload) != need:
        raise OniError(f"uncompressed frame has {len(payload)} bytes, expected {need} ({count} values)")
    return np.frombuffer(payload, dtype=dt).astype(np.dtype(dtype).newbyteorder("="), copy=True)


def encode_uncompressed(values: np.ndarray) -> bytes:
    return np.ascontiguousarray(values, dtype=np.dtype(values.dtype).newbyteorder("<")).tobytes()


# ----------------------------------------------------------------------------------------------------------
# 16z decoding


def _resolve_leads(pos: np.ndarray, three: np.ndarray) -> np.ndarray:
    """Which escape leads at sorted byte positions *pos* start a token (a lead swallows 1 or, if *three*, 2
    following bytes; a lead that is swallowed by an earlier token is not a token start)."""
    k = len(pos)
    if k == 0:
        return np.zeros(0, dtype=bool)
    d1 = np.full(k, 99, dtype=np.int64)
    d1[1:] = pos[1:] - pos[:-1]
    d2 = np.full(k, 99, dtype=np.int64)
    d2[2:] = pos[2:] - pos[:-2]
    three_prev1 = np.zeros(k, dtype=bool)
    three_prev1[1:] = three[:-1]
    three_prev2 = np.zeros(k, dtype=bool)
    three_prev2[2:] = three[:-2]
    by_prev1 = (d1 == 1) | ((d1 == 2) & three_prev1)  # lead j-1 (if a start) swallows lead j
    by_prev2 = (d2 == 2) & three_prev2  # lead j-2 (if a start and 3 bytes long) swallows lead j
    if not (by_prev1.any() or by_prev2.any()):
        return np.ones(k, dtype=bool)
    s = np.ones(k, dtype=bool)
    for _ in range(_JACOBI_STEPS):
        nxt = np.ones(k, dtype=bool)
        nxt[1:] &= ~(by_prev1[1:] & s[:-1])
        nxt[2:] &= ~(by_prev2[2:] & s[:-2])
        if np.array_equal(nxt, s):
            return s
        s = nxt
    # Long chains of adjacent leads (never seen in real frames): exact sequential pass over the leads only.
    out = np.zeros(k, dtype=bool)
    reach = -1
    for j, (p, t) in enumerate(zip(pos.tolist(), three.tolist(), strict=True)):
        if p >= reach:
            out[j] = True
            reach = p + (3 if t else 2)
    return out


def _byte_tables() -> tuple[np.ndarray, ...]:
    """Per start byte: is it an escape lead; delta and pixel count of its first and second operation."""
    b = np.arange(256)
    hi, lo = b >> 4, b & 0x0F
    nib = b < 0xE0
    lead = (nib & (lo == 0x0F)) | (b == 0xFF)
    delta1 = np.where(nib, 6 - hi, 0) & 0xFFFF  # v ← v − (h − 6); an 0xFF lead's escape is filled in later
    count1 = np.where(nib | (b == 0xFF), 1, 2 * (b - 0xE0))  # 0xE0 + k: 2k repeats
    emits2 = nib & (lo != 0x0D)  # low nibble 0xD is padding; 0xF is an escape (filled in later)
    delta2 = np.where(emits2 & (lo != 0x0F), 6 - lo, 0) & 0xFFFF
    return lead, delta1.astype(np.uint16), count1.astype(np.intp), delta2.astype(np.uint16), emits2.astype(np.intp)


_LEAD, _DELTA1, _COUNT1, _DELTA2, _COUNT2 = _byte_tables()


def _stream_ops(stream: np.ndarray, first: int) -> tuple[np.ndarray, np.ndarray]:
    """The 16z byte *stream* (after the first value) as operations: (value after each op, pixels it emits).

    Every token start byte gives two operations (high and low nibble; a run or an 0xFF escape uses only the
    first). Deltas accumulate with a wrapping uint16 ``cumsum``; an absolute value becomes the delta from the
    value before it, which a first ``cumsum`` over the deltas alone provides for all of them at once.
    """
    m = len(stream)
    b = np.zeros(m + 2, dtype=np.uint8)
    b[:m] = stream
    pos = np.flatnonzero(_LEAD[b[:m]])
    three = b[pos + 1] < 0x80  # absolute escape: two more bytes
    starting = _resolve_leads(pos, three)
    leads, long3 = pos[starting], three[starting]
    if len(leads) and leads[-1] + (2 if long3[-1] else 1) >= m:
        raise OniError(f"16z stream ends inside an escape sequence (token at stream byte {int(leads[-1])})")
    start = np.ones(m, dtype=bool)
    start[leads + 1] = False
    start[leads[long3] + 2] = False
    s = np.flatnonzero(start)
    bs = b[s]

    n = 2 * len(s) + 1
    deltas = np.empty(n, dtype=np.uint16)
    counts = np.empty(n, dtype=np.intp)
    deltas[0], counts[0] = first, 1
    deltas[1::2], deltas[2::2] = _DELTA1[bs], _DELTA2[bs]
    counts[1::2], counts[2::2] = _COUNT1[bs], _COUNT2[bs]

    e1 = b[leads + 1].astype(np.int32)
    e2 = b[leads + 2].astype(np.int32)
    ops = 1 + 2 * np.searchsorted(s, leads) + (b[leads] != 0xFF)  # an 0xFF lead escapes in op 1, a nibble in op 2
    deltas[ops] = np.where(long3, (e1 << 8) | e2, 192 - e1) & 0xFFFF  # v ← v − (e − 192), or v ← e·256 + next
    absolute = np.concatenate(([0], ops[long3]))
    targets = deltas[absolute].copy()
    deltas[absolute] = 0
    partial = np.cumsum(deltas, dtype=np.uint16)
    jumps = np.empty(len(absolute), dtype=np.uint16)
    jumps[0] = targets[0]
    jumps[1:] = targets[1:] - targets[:-1] - (partial[absolute[1:]] - partial[absolute[:-1]])
    deltas[absolute] = jumps
    return np.cumsum(deltas, dtype=np.uint16), counts


def _check_count(counts: np.ndarray, count: int | None, codec: str) -> None:
    total = int(counts.sum())
    if count is not None and total != count:
        raise OniError(f"{codec} stream decodes to {total} values, expected {count}")


def _u16(payload: bytes | np.ndarray, at: int, what: str) -> int:
    if len(payload) < at + 2:
        raise OniError(f"payload too short for {what} ({len(payload)} bytes)")
    return int(payload[at]) | (int(payload[at + 1]) << 8)


def _as_bytes_array(payload: bytes | bytearray | memoryview | np.ndarray) -> np.ndarray:
    if isinstance(payload, np.ndarray):
        return payload.astype(np.uint8, copy=False).ravel()
    return np.frombuffer(payload, dtype=np.uint8)


def decode_16z(payload: bytes, count: int | None = None) -> np.ndarray:
    """``16zP`` payload → uint16 values (*count* of them, if given: anything else raises OniError)."""
    buf = _as_bytes_array(payload)
    first = _u16(buf, 0, "the first value")
    values, counts = _stream_ops(buf[2:], first)
    _check_count(counts, count, "16z")
    return np.repeat(values, counts)


def decode_16zt(payload: bytes, count: int | None = None) -> np.ndarray:
    """``16zT`` payload (u16 N, N table values, then 16z over table indices) → uint16 values."""
    buf = _as_bytes_array(payload)
    n = _u16(buf, 0, "the table size")
    table_end = 2 + 2 * n
    if len(buf) < table_end + 2:
        raise OniError(f"16zT table of {n} values and first index need {table_end + 2} bytes, payload has {len(buf)}")
    table = buf[2:table_end].view("<u2")
    first = _u16(buf, table_end, "the first index")
    indices, counts = _stream_ops(buf[table_end + 2 :], first)
    _check_count(counts, count, "16zT")
    top = int(indices.max())  # ops that emit nothing hold an emitted op's value, so this is the largest index used
    if top >= n:
        raise OniError(f"16zT stream uses index {top}, but the table holds only {n} values")
    return np.repeat(table[indices].astype(np.uint16), counts)


# ----------------------------------------------------------------------------------------------------------
# 16z encoding


def _encode_stream(values: np.ndarray, what: str = "16z cannot encode value") -> np.ndarray:
    """The 16z byte stream after the first value of *values* (uint16, 1-D) as uint8.

    Vectorised in int32 over the deltas: which deltas pair into a nibble byte, which one is carried into the
    lead byte of the large delta that follows, which one pads the end; then the pairs of unchanged values
    folded into run bytes, and one scatter into the output.
    """
    n = len(values)
    if n < 2:
        return np.zeros(0, dtype=np.uint8)
    v = values.astype(np.int32)
    cur = v[1:]
    d = (v[:-1] - cur).astype(np.int16).astype(np.int32)  # previous − current, wrapped to int16 (C cast)
    k = len(d)
    nib = d + 6
    small = nib.view(np.uint32) <= 12  # |d| <= 6
    large = ~small
    idx = np.arange(k, dtype=np.int32)
    last_large = np.maximum.accumulate(np.where(small, np.int32(-1), idx))
    odd = ((idx - last_large) & 1) == 0  # position within the run of small deltas is odd
    pair = small & odd
    next_large = np.empty(k, dtype=bool)
    next_large[:-1] = large[1:]
    next_large[-1] = True
    pending = small & ~odd & next_large  # unpaired last nibble of a run
    pad_last = bool(pending[-1])
    carried = pending.copy()
    carried[-1] = False  # the last one is padded instead
    near = (d + 63).view(np.uint32) <= 126  # |d| <= 63: a 2-byte large delta, else 3 bytes (absolute)
    bad = large & ~near & (cur >= 32768)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise OniError(
            f"{what} {int(cur[i])} at position {i + 1}: it jumps by more than 63 from "
            f"{int(v[i])} and absolute values must be < 32768"
        )
    emit = pair | large
    if pad_last:
        emit[-1] = True
    prev_nib = np.empty(k, dtype=np.int32)
    prev_nib[0] = 0
    prev_nib[1:] = nib[:-1]
    carried_before = np.zeros(k, dtype=bool)
    carried_before[1:] = carried[:-1]
    full_byte = (prev_nib << 4) | nib  # a pair (where pair)
    full_byte = np.where(large, np.where(carried_before, (prev_nib << 4) | 0x0F, 0xFF), full_byte)
    e = np.flatnonzero(emit)
    byte = full_byte[e]
    lg = large[e]
    ne_last = int(nib[-1])
    if pad_last:
        byte[-1] = (ne_last << 4) | 0x0D
    nr = near[e]
    lengths = np.where(lg, np.where(nr, 2, 3), 1).astype(np.int32)
    pr = ~lg
    if pad_last:
        pr[-1] = False
    zero = pr & (byte == 0x66)  # a pair of unchanged values: goes into a run byte
    tail = np.zeros(len(e), dtype=bool)
    if zero.any():  # runs of k pairs: 0xEF per 15 pairs, then 0xE0 + (k mod 15)
        j = np.arange(len(e), dtype=np.int32)
        run_start = zero.copy()
        run_start[1:] &= ~zero[:-1]
        k_in_run = j - np.maximum.accumulate(np.where(run_start, j, np.int32(0)))
        run_end = zero.copy()
        run_end[:-1] &= ~zero[1:]
        full = zero & (k_in_run % 15 == 14)
        tail = zero & run_end & ~full
        byte = np.where(full, 0xEF, np.where(tail, 0xE0 + (k_in_run + 1) % 15, byte))
        lengths[zero & ~full & ~tail] = 0
    ends = np.cumsum(lengths)
    offsets = ends - lengths
    out = np.empty(int(ends[-1]) if len(ends) else 0, dtype=np.uint8)
    keep = lengths > 0
    out[offsets[keep]] = byte[keep]
    at, el = offsets[lg], e[lg]
    dl, cl, nrl = d[el], cur[el], nr[lg]
    out[at + 1] = np.where(nrl, dl + 192, cl >> 8)
    out[at[~nrl] + 2] = cl[~nrl] & 0xFF
    if len(e) >= 2 and pad_last and ne_last == 6 and tail[-2]:
        # OpenNI writes a final padding byte before the last run byte; that order decodes the same only
        # when the padded nibble is "unchanged" (6), so follow it exactly then and write correct order else.
        out[-2], out[-1] = out[-1], out[-2]
    return out


def _flat_u16(values: np.ndarray) -> np.ndarray:
    a = np.asarray(values)
    if a.dtype != np.uint16:
        if not np.issubdtype(a.dtype, np.integer) or (a.size and (a.min() < 0 or a.max() > 0xFFFF)):
            raise OniError(f"depth values must be uint16 (got {a.dtype})")
        a = a.astype(np.uint16)
    flat = a.ravel()
    if flat.size == 0:
        raise OniError("cannot encode an empty frame")
    return flat


def encode_16z(values: np.ndarray) -> bytes:
    """uint16 values → ``16zP`` payload (values ≥ 32768 only where they follow a value within ±63)."""
    flat = _flat_u16(values)
    return int(flat[0]).to_bytes(2, "little") + _encode_stream(flat).tobytes()


def encode_16zt(values: np.ndarray) -> bytes:
    """uint16 values → ``16zT`` payload (table of the distinct values, ascending, then 16z over indices).

    Like OpenNI's encoder, this needs table indices below 32768 wherever the index jumps by more than 63,
    i.e. a frame of at most 32768 distinct values (depth in mm has at most ``xnDeviceMaxDepth`` + 1).
    """
    flat = _flat_u16(values)
    present = np.bincount(flat, minlength=0x10000) > 0  # the distinct values in O(n), no sort
    table = np.flatnonzero(present)
    indices = (np.cumsum(present, dtype=np.int32) - 1)[flat]  # value → its place in the table
    if len(table) > 0xFFFF:
        raise OniError(f"16zT cannot encode a frame with {len(table)} distinct values (at most 65535)")
    indices = indices.astype(np.uint16)
    head = len(table).to_bytes(2, "little") + table.astype("<u2").tobytes() + int(indices[0]).to_bytes(2, "little")
    what = "16zT cannot encode (a frame with more than 32768 distinct values) table index"
    return head + _encode_stream(indices, what).tobytes()


# ----------------------------------------------------------------------------------------------------------
# Other formats (rare; plain Python loops are fast enough)


def decode_8z(payload: bytes, count: int | None = None) -> np.ndarray:
    """``Im8z`` payload (8-bit gray, 16z-like nibbles) → uint8 values."""
    data = bytes(payload)
    if not data:
        raise OniError("Im8z payload is empty")
    out = bytearray()
    v = data[0]
    out.append(v)
    i, m = 1, len(data)

    def at(j: int) -> int:
        if j >= m:
            raise OniError(f"Im8z stream ends inside a token at byte {j}")
        return data[j]

    while i < m:
        c = data[i]
        if c < 0xE0:
            v = (v - ((c >> 4) - 6)) & 0xFF
            out.append(v)
            low = c & 0x0F
            if low == 0x0F:
                i += 1
                v = at(i)
                out.append(v)
            elif low != 0x0D:
                v = (v - (low - 6)) & 0xFF
                out.append(v)
            i += 1
        elif c >= 0xF0:
            nxt = at(i + 1)
            v = ((c & 0x0F) << 4) | (nxt >> 4)
            out.append(v)
            low = nxt & 0x0F
            if low == 0x0F:
                v = at(i + 2)
                out.append(v)
                i += 3
            else:
                if low != 0x0D:
                    v = (v - (low - 6)) & 0xFF
                    out.append(v)
                i += 2
        else:
            out.extend(bytes([v]) * (2 * (c - 0xE0)))
            i += 1
    if count is not None and len(out) != count:
        raise OniError(f"Im8z stream decodes to {len(out)} values, expected {count}")
    return np.frombuffer(bytes(out), dtype=np.uint8).copy()


def decode_ps(payload: bytes, count: int | None = None) -> np.ndarray:
    """The PS1080 "PS compressed" depth format (a stream of 4-bit codes, high nibble first) → uint16 values.

    Codes: 0x0–0xC delta (code − 6); 0xD padding; 0xE then n: repeat the last value n + 1 times; 0xF then
    a code ≥ 8: 7-bit delta ((a − 8)·16 + b − 64) over two more codes; 0xF then a code < 8: absolute value
    over four codes. On the device these are shift (disparity) values, mapped to depth through ``S2D``.
    """
    raw = _as_bytes_array(payload)
    codes = np.empty(2 * len(raw), dtype=np.uint8)
    codes[0::2], codes[1::2] = raw >> 4, raw & 0x0F
    nibbles = codes.tolist()
    m = len(nibbles)
    out: list[int] = []
    v = 0
    i = 0

    def at(j: int) -> int:
        if j >= m:
            raise OniError(f"PS-compressed stream ends inside a token at nibble {j}")
        return nibbles[j]

    while i < m:
        c = nibbles[i]
        if c < 0x0D:
            v = (v + c - 6) & 0xFFFF
            out.append(v)
            i += 1
        elif c == 0x0D:
            i += 1
        elif c == 0x0E:
            out.extend([v] * (at(i + 1) + 1))
            i += 2
        else:
            a = at(i + 1)
            if a & 0x8:
                v = (v + (((a - 8) << 4) | at(i + 2)) - 64) & 0xFFFF
                i += 3
            else:
                v = (a << 12) | (at(i + 2) << 8) | (at(i + 3) << 4) | at(i + 4)
                i += 5
            out.append(v)
    if count is not None and len(out) != count:
        raise OniError(f"PS-compressed stream decodes to {len(out)} values, expected {count}")
    return np.array(out, dtype=np.uint16)


def decode_jpeg(payload: bytes) -> np.ndarray:
    """A JPEG/JFIF payload → (H, W, 3) uint8 RGB or (H, W) gray, with Pillow."""
    try:
        from PIL import Image
    except ImportError as exc:  # pragma: no cover - Pillow is a dependency of wamrt
        raise OniError("decoding JPEG frames needs Pillow (pip install pillow)") from exc
    try:
        with Image.open(io.BytesIO(payload)) as img:
            if img.format != "JPEG":
                raise OniError(f"payload is {img.format}, not JPEG")
            img = img.convert("L" if img.mode == "L" else "RGB")
            return np.asarray(img).copy()
    except (OSError, ValueError, SyntaxError) as exc:
        raise OniError(f"bad JPEG payload: {exc}") from exc


# ----------------------------------------------------------------------------------------------------------
# Dispatch

DEPTH_CODECS = (CODEC_NONE, CODEC_16Z, CODEC_16ZT)
CODEC_ALIASES = {
    "none": CODEC_NONE,
    "uncompressed": CODEC_NONE,
    "16z": CODEC_16Z,
    "16zp": CODEC_16Z,
    "16zt": CODEC_16ZT,
}


def canonical_codec(name: str) -> str:
    """``16zT`` for "16zT" or "16zt"; ``16zP`` for "16z"; ``NONE`` for "none"/"uncompressed"."""
    codec = CODEC_ALIASES.get(name.lower())
    if codec is None:
        raise OniError(f"unknown depth codec {name!r} (supported: NONE, 16zP (16z), 16zT)")
    return codec


def decode_depth(codec: str, payload: bytes, count: int | None = None) -> np.ndarray:
    """A 16-bit frame payload (depth, IR, gray16) → uint16 values (*count* of them, if given)."""
    if codec == CODEC_16ZT:
        return decode_16zt(payload, count)
    if codec == CODEC_16Z:
        return decode_16z(payload, count)
    if codec == CODEC_NONE:
        return decode_uncompressed(payload, count)
    raise OniError(f"unknown codec {codec!r} for a 16-bit stream")


def encode_depth(codec: str, values: np.ndarray) -> bytes:
    codec = canonical_codec(codec)
    if codec == CODEC_16ZT:
        return encode_16zt(values)
    if codec == CODEC_16Z:
        return encode_16z(values)
    return encode_uncompressed(_flat_u16(values))
