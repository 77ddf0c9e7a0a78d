"""Logging set-up for the daemon and tools, and a rate limiter for messages that may repeat fast."""

from __future__ import annotations

import logging
import os
import sys
import threading
import time

log = logging.getLogger("wamrt")


def setup_logging(level: str = "info", *, verbose: bool = False) -> None:
    """Log to stderr; under systemd (journald) without timestamps, since the journal adds its own."""
    fmt = (
        "%(levelname)s %(name)s: %(message)s"
        if os.environ.get("JOURNAL_STREAM")
        else "%(asctime)s %(levelname)-7s %(name)s: %(message)s"
    )
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(fmt))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(logging.DEBUG if verbose else getattr(logging, level.upper()))


class RateLimitedLog:
    """Logs a message at most once per *interval* seconds per key, counting what it suppressed.

    Thread-safe: zenoh callbacks call it from their own threads.
    """

    def __init__(self, logger: logging.Logger, interval: float = 5.0) -> None:
        self._logger = logger
        self._interval = interval
        self._last: dict[str, tuple[float, int]] = {}
        self._lock = threading.Lock()

    def warning(self, key: str, message: str) -> None:
        now = time.monotonic()
        with self._lock:
            last, suppressed = self._last.get(key, (-1e18, 0))
            if now - last < self._interval:
                self._last[key] = (last, suppressed + 1)
                return
            self._last[key] = (now, 0)
        extra = f" ({suppressed} more since last report)" if suppressed else ""
        self._logger.warning("%s%s", message, extra)
