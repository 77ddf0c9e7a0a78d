"""Durable files: what the user produced (samples, learned trajectories, recordings) is written atomically.

A write goes to a temporary file in the target's directory, is flushed and fsync'ed, renamed over the
target with ``os.replace`` and the directory is fsync'ed, so after a crash (kill -9, power loss) the
target holds either the old or the new content, never a half file.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any


def fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # some filesystems cannot open directories
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, mode: int = 0o644) -> Path:
    """Replace *path* with *data* atomically and durably; raises ``OSError`` (e.g. ENOSPC) leaving the old file."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(target.parent)
    return target


def atomic_write_json(path: str | os.PathLike[str], doc: Any, indent: int | None = 2) -> Path:
    """*doc* as JSON (plain ``json``: dicts, lists, numbers), written with :func:`atomic_write_bytes`."""
    text = json.dumps(doc, indent=indent) + "\n"
    return atomic_write_bytes(path, text.encode("utf-8"))
