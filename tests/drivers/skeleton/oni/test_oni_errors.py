"""Corrupt, truncated, empty and unsupported recordings raise OniError naming the record and byte offset."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from wamrt.drivers.skeleton.oni import NodeType, OniError, OniReader
from wamrt.errors import WamrtError

FIRST_DEPTH = 100338  # Kinect sample: record 122, NEW_DATA, fields 40 bytes, payload 105410 bytes
DEPTH1_ADDED = 1587  # record 27, NODE_ADDED of Depth1


def damaged(tmp_path: Path, src: Path, cut: int | None = None, patch: dict[int, bytes] | None = None) -> Path:
    data = bytearray(src.read_bytes()[:cut])
    for at, raw in (patch or {}).items():
        data[at : at + len(raw)] = raw
    out = tmp_path / "kinect.oni"
    out.write_bytes(bytes(data))
    return out


def test_error_type() -> None:
    assert issubclass(OniError, WamrtError)


def test_truncated_file_header(tmp_path: Path, kinect: Path) -> None:
    with pytest.raises(OniError, match=r"^kinect\.oni: at byte 0: truncated file header \(10 of 24 bytes\)$"):
        OniReader(damaged(tmp_path, kinect, cut=10))
    (tmp_path / "empty.oni").write_bytes(b"")
    with pytest.raises(OniError, match=r"truncated file header \(0 of 24 bytes\)"):
        OniReader(tmp_path / "empty.oni")


def test_bad_magic(tmp_path: Path, kinect: Path) -> None:
    with pytest.raises(OniError, match=r"not an OpenNI recording: magic b'NI11'"):
        OniReader(damaged(tmp_path, kinect, patch={0: b"NI11"}))


def test_unsupported_version(tmp_path: Path, kinect: Path) -> None:
    with pytest.raises(OniError, match=r"at byte 4: unsupported file version 1\.0\.2\.0"):
        OniReader(damaged(tmp_path, kinect, patch={6: b"\x02\x00"}))


def test_header_only_recording(tmp_path: Path, kinect: Path) -> None:
    with pytest.raises(OniError, match=r"^kinect\.oni: at byte 24: empty recording: no records after the file header"):
        OniReader(damaged(tmp_path, kinect, cut=24))


@pytest.mark.parametrize("use_seek_table", [True, False])
def test_truncated_record_payload(tmp_path: Path, kinect: Path, use_seek_table: bool) -> None:
    path = damaged(tmp_path, kinect, cut=150000)
    expected = (
        "kinect.oni: record 122 (NEW_DATA) at byte 100338: payload runs past end of file "
        "(needs 105410 bytes, 49622 left)"
    )
    with pytest.raises(OniError) as err:
        OniReader(path, use_seek_table=use_seek_table)  # the seek tables are gone with the end of the file
    assert str(err.value) == expected
    assert (err.value.record, err.value.record_type, err.value.offset) == (122, "NEW_DATA", 100338)


def test_truncated_record_header_and_fields(tmp_path: Path, kinect: Path) -> None:
    with pytest.raises(
        OniError, match=r"record 122 at byte 100338: truncated record header \(needs 28 bytes, 10 left\)"
    ):
        OniReader(damaged(tmp_path, kinect, cut=FIRST_DEPTH + 10))
    with pytest.raises(OniError, match=r"record 122 \(NEW_DATA\) at byte 100338: fields run past end of file"):
        OniReader(damaged(tmp_path, kinect, cut=FIRST_DEPTH + 30))


def test_file_cut_at_a_record_boundary_opens_as_unfinished(tmp_path: Path, kinect: Path) -> None:
    with OniReader(damaged(tmp_path, kinect, cut=FIRST_DEPTH + 40 + 105410)) as r:
        assert r.complete is False and r.end_offset is None
        assert r.depth_node.frame_count == 1 and r.node("Image1").frame_count == 1
        assert r.read_frame(r.depth_node, 1).data.shape == (480, 640)


def test_unknown_codec(tmp_path: Path, kinect: Path) -> None:
    codec_at = DEPTH1_ADDED + 28 + 4 + len(b"Depth1\0") + 4
    path = damaged(tmp_path, kinect, patch={codec_at: b"XYZW"})
    with pytest.raises(OniError) as err:
        OniReader(path)
    assert (
        str(err.value)
        == "kinect.oni: record 27 (NODE_ADDED) at byte 1587: unknown codec 'XYZW' for depth node 'Depth1'"
    )


def test_bad_record_magic_and_unknown_record_type(tmp_path: Path, kinect: Path) -> None:
    with pytest.raises(OniError, match=r"record 38 at byte 26282: bad record magic 0x0052494F"):
        OniReader(damaged(tmp_path, kinect, patch={26282: struct.pack("<I", 0x0052494F)}))
    with pytest.raises(OniError, match=r"record 38 \(0x1F\) at byte 26282: unknown record type 0x1F"):
        OniReader(damaged(tmp_path, kinect, patch={26286: struct.pack("<I", 0x1F)}))


def test_fields_smaller_than_the_record(tmp_path: Path, kinect: Path) -> None:
    # INT_PROPERTY record 1 (offset 100) claims 8 bytes of value, but its fields end after the name
    with pytest.raises(OniError, match=r"record 1 \(INT_PROPERTY\) at byte 100: fields too short for value"):
        OniReader(damaged(tmp_path, kinect, patch={100 + 12: struct.pack("<I", 58)}))
    with pytest.raises(OniError, match=r"record 1 \(INT_PROPERTY\) at byte 100: fields size 20 is smaller"):
        OniReader(damaged(tmp_path, kinect, patch={100 + 12: struct.pack("<I", 20)}))


@pytest.mark.parametrize("use_seek_table", [True, False])
def test_garbage_in_a_16zt_stream(tmp_path: Path, kinect: Path, use_seek_table: bool) -> None:
    stream_at = FIRST_DEPTH + 40 + 2 + 2 * 441 + 2  # after the table of 441 values and the first index
    junk = np.random.default_rng(7).integers(0, 256, 4000, dtype=np.uint8).tobytes()
    path = damaged(tmp_path, kinect, patch={stream_at + 50000: junk})
    with OniReader(path, use_seek_table=use_seek_table) as r:
        assert r.read_frame(r.depth_node, 2).data.shape == (480, 640)  # the other frames are fine
        with pytest.raises(OniError) as err:
            r.read_frame(r.depth_node, 1)
        where = "record 122 (NEW_DATA)" if not use_seek_table else "NEW_DATA record"
        assert str(err.value).startswith(f"kinect.oni: {where} at byte 100338: frame 1 of node 'Depth1': 16zT stream")
        with pytest.raises(OniError, match="frame 1 of node 'Depth1'"):
            list(r.frames())


def test_table_size_beyond_the_payload(tmp_path: Path, kinect: Path) -> None:
    path = damaged(tmp_path, kinect, patch={FIRST_DEPTH + 40: b"\xff\xff"})
    with OniReader(path) as r, pytest.raises(OniError, match=r"at byte 100338: frame 1 .*table of 65535 values"):
        r.read_frame(r.depth_node, 1)


def test_seek_table_that_points_elsewhere(tmp_path: Path, kinect: Path) -> None:
    seek_at = DEPTH1_ADDED + 28 + 4 + 7 + 4 + 4 + 4 + 8 + 8
    path = damaged(tmp_path, kinect, patch={seek_at: struct.pack("<Q", FIRST_DEPTH)})
    with pytest.raises(OniError, match=r"NEW_DATA record at byte 100338: node 'Depth1''s seek table position"):
        OniReader(path)
    with OniReader(path, use_seek_table=False) as r:  # a walk of the records does not need the table
        assert r.depth_node.frame_count == 12


def test_recording_without_frames(tmp_path: Path, empty_image_recording: bytes) -> None:
    path = tmp_path / "empty_image.oni"
    path.write_bytes(empty_image_recording)
    assert path.stat().st_size == 24 + 75 + 28
    with OniReader(path) as r:
        assert r.complete and [(n.name, n.type, n.frame_count) for n in r.nodes] == [("Image1", NodeType.IMAGE, 0)]
        assert list(r.frames(NodeType.IMAGE)) == []
        with pytest.raises(OniError, match="node 'Image1' has no frames"):
            r.read_frame("Image1", 1)
        with pytest.raises(OniError, match="no depth node in this recording"):
            _ = r.depth_node
        with pytest.raises(OniError, match="has no frames"):
            r.read_frame("Image1", 13)


def test_missing_frame_number_and_nodes(kinect: Path) -> None:
    with OniReader(kinect) as r:
        with pytest.raises(OniError, match=r"has no frame 13 \(frames 1\.\.12\)"):
            r.read_frame(r.depth_node, 13)
        with pytest.raises(OniError, match="no node named 'Hands'"):
            r.node("Hands")
        with pytest.raises(OniError, match="no node with id 9"):
            r.node(9)
        with pytest.raises(OniError, match="records no resolution"):
            r.camera("Device1")
    with pytest.raises(OniError, match="cannot open"):
        OniReader(kinect.parent / "no-such-file.oni")


def test_random_damage_raises_only_oni_error(tmp_path: Path, kinect: Path, primesense: Path) -> None:
    rng = np.random.default_rng(3)
    for src in (kinect, primesense):
        data = src.read_bytes()
        cuts = [int(c) for c in rng.integers(0, len(data), 25)]
        patches = [{int(rng.integers(0, 32000)): bytes(rng.integers(0, 256, 4, dtype=np.uint8))} for _ in range(40)]
        for cut, patch in [(c, None) for c in cuts] + [(None, p) for p in patches]:
            path = damaged(tmp_path, src, cut=cut, patch=patch)
            for use_seek_table in (True, False):
                try:
                    with OniReader(path, use_seek_table=use_seek_table) as r:
                        for node in r.nodes:
                            refs = list(r.frames(node, decode=False))  # every record header is checked
                            if refs:
                                r.read_frame(node, refs[-1].number)
                except OniError as exc:
                    assert " at byte " in str(exc)
