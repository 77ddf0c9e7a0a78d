"""``wamrt oni info FILE``: what a recording holds — nodes, codecs, frame counts, duration, geometry.

:func:`main` is the command (``main(["FILE", "--json"])``); the CLI only has to hand it its arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import Counter
from typing import Any

from .errors import OniError
from .format import ALL_ONES_32, ALL_ONES_64, CODEC_DESCRIPTIONS, RecordType
from .reader import NodeInfo, OniReader


def _node_info(n: NodeInfo, payload_bytes: int) -> dict[str, Any]:
    first, last = n.first_timestamp_us, n.last_timestamp_us
    span = (last - first) / 1e6 if first is not None and last is not None else None
    fov = n.field_of_view()
    cam = n.camera if fov else None
    fmt = n.pixel_format
    declared = n.declared_frames
    return {
        "id": n.node_id,
        "name": n.name,
        "type": n.type_name.lower(),
        "codec": n.codec,
        "codec_description": CODEC_DESCRIPTIONS.get(n.codec, "unknown codec"),
        "pixel_format": fmt.name if fmt is not None else None,
        "width": n.width,
        "height": n.height,
        "fps": n.fps,
        "frames": n.frame_count,
        "declared_frames": None if declared in (None, ALL_ONES_32) else declared,
        "first_timestamp_us": first,
        "last_timestamp_us": last,
        "duration_s": span,
        "measured_fps": (n.frame_count - 1) / span if span else None,
        "hfov_rad": fov[0] if fov else None,
        "vfov_rad": fov[1] if fov else None,
        "hfov_deg": math.degrees(fov[0]) if fov else None,
        "vfov_deg": math.degrees(fov[1]) if fov else None,
        "fov_source": fov[2] if fov else None,
        "fx": cam.fx if cam else None,
        "fy": cam.fy if cam else None,
        "mirror": n.mirror,
        "zpd_mm": n.zpd,
        "zpps_mm": n.zpps,
        "max_depth": n.max_depth,
        "seek_table": bool(n.seek_table_pos),
        "payload_bytes": payload_bytes,
        "mean_frame_bytes": payload_bytes / n.frame_count if n.frame_count else None,
        "properties": len(n.properties),
    }


def info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Everything :func:`info_text` prints, as a JSON-ready dict (walks the whole file; OniError if corrupt)."""
    with OniReader(path, use_seek_table=False) as r:
        counts: Counter[str] = Counter()
        payload: Counter[int] = Counter()
        after_end = 0
        seen_end = False
        for rec in r.records():
            counts[rec.type_name] += 1
            after_end += seen_end
            seen_end = seen_end or rec.header.record_type == RecordType.END
            if rec.header.record_type == RecordType.NEW_DATA:
                payload[rec.header.node_id] += rec.header.payload_size
        nodes = [_node_info(n, payload[n.node_id]) for n in r.nodes]
        firsts = [n["first_timestamp_us"] for n in nodes if n["first_timestamp_us"] is not None]
        lasts = [n["last_timestamp_us"] for n in nodes if n["last_timestamp_us"] is not None]
        h = r.header
        return {
            "file": os.path.basename(os.fspath(path)),
            "size_bytes": r.size,
            "version": str(h.version),
            "old32": h.old32,
            "header_max_timestamp_us": None if h.max_timestamp == ALL_ONES_64 else h.max_timestamp,
            "header_max_node_id": None if h.max_node_id == ALL_ONES_32 else h.max_node_id,
            "complete": bool(r.complete),
            "end_offset": r.end_offset,
            "records": sum(counts.values()),
            "record_counts": dict(counts),
            "records_after_end": after_end,
            "duration_s": (max(lasts) - min(firsts)) / 1e6 if firsts else None,
            "nodes": nodes,
        }


def _fmt(value: Any, spec: str = "", none: str = "-") -> str:
    return none if value is None else format(value, spec)


def info_text(path: str | os.PathLike[str]) -> str:
    """A human-readable summary of the recording at *path*."""
    d = info(path)
    end = f"END at byte {d['end_offset']:,}" if d["complete"] else "no END record (cut or unfinished)"
    if d["records_after_end"]:
        end += f", {d['records_after_end']} records after END"
    counts = ", ".join(f"{k} {v}" for k, v in d["record_counts"].items())
    lines = [
        f"{d['file']}: OpenNI recording, file version {d['version']}{' (32-bit positions)' if d['old32'] else ''}, "
        f"{d['size_bytes']:,} bytes",
        f"  {d['records']} records ({counts})",
        f"  end: {end}",
        f"  duration {_fmt(d['duration_s'], '.3f')} s; header max timestamp "
        f"{_fmt(d['header_max_timestamp_us'], ',')} µs, max node id {_fmt(d['header_max_node_id'])}",
    ]
    for n in d["nodes"]:
        res = f"{n['width']}x{n['height']} @ {n['fps']} fps" if n["width"] else "no resolution"
        lines.append(
            f"  node {n['id']} {n['name']!r}: {n['type']}, codec {n['codec'] or 'null'} "
            f"({n['codec_description']}), {res}"
        )
        if n["frames"] or n["type"] in ("depth", "image", "ir"):
            declared = (
                "" if n["declared_frames"] in (None, n["frames"]) else f" (NODE_ADDED says {n['declared_frames']})"
            )
            lines.append(
                f"    {n['frames']} frames{declared}, ts {_fmt(n['first_timestamp_us'], ',')} … "
                f"{_fmt(n['last_timestamp_us'], ',')} µs ({_fmt(n['duration_s'], '.3f')} s, "
                f"measured {_fmt(n['measured_fps'], '.2f')} fps), {_fmt(n['mean_frame_bytes'], ',.0f')} bytes/frame, "
                f"seek table {'yes' if n['seek_table'] else 'no'}"
            )
        if n["type"] in ("depth", "image", "ir"):
            fov = (
                (
                    f"FOV {_fmt(n['hfov_deg'], '.2f')}° x {_fmt(n['vfov_deg'], '.2f')}° ({n['fov_source']}), "
                    f"fx {_fmt(n['fx'], '.2f')} px"
                )
                if n["hfov_rad"]
                else "no FOV recorded"
            )
            depth = (
                (f", ZPD {_fmt(n['zpd_mm'])} mm, ZPPS {_fmt(n['zpps_mm'], '.4f')} mm, max depth {_fmt(n['max_depth'])}")
                if n["type"] == "depth"
                else ""
            )
            lines.append(
                f"    {fov}, mirror {'on' if n['mirror'] else 'off'}, pixel format {_fmt(n['pixel_format'])}{depth}"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``info FILE...``: the summary of each recording (``--json``: the :func:`info` dicts); 1 on OniError."""
    parser = argparse.ArgumentParser(prog="wamrt oni info", description="summarise OpenNI recordings (.oni)")
    parser.add_argument("files", nargs="+", help=".oni recordings")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = parser.parse_args(argv)
    status = 0
    for path in args.files:
        try:
            print(json.dumps(info(path), indent=2) if args.json else info_text(path))
        except OniError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 1
    return status
