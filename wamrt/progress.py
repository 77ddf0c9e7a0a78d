"""One progress reporter for every job that takes more than a few seconds: done/total, rate and ETA, on stderr.

On a terminal it redraws one line (``\\r``); elsewhere (a log, a pipe, journald) it writes a line at most every
``every_s`` seconds and at the end, so logs stay short. Totals may be unknown (None): then it shows the count
and the rate only. Nothing goes to stdout, which stays the command's output.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


def eta_text(seconds: float | None) -> str:
    """``1 h 02 min``, ``3 min 05 s``, ``12 s``, or ``?``."""
    if seconds is None or seconds != seconds or seconds < 0:
        return "?"
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"


class Progress:
    """``step()`` after each unit of work; ``done()`` at the end (or use it as a context manager)."""

    def __init__(
        self,
        total: int | None,
        what: str,
        unit: str = "steps",
        *,
        stream: TextIO | None = None,
        every_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total, self.what, self.unit = total, what, unit
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self._clock = clock
        self.count = 0
        self.t0 = self._clock()
        self._last = -float("inf")
        self._finished = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.done()

    @property
    def elapsed(self) -> float:
        return self._clock() - self.t0

    def rate(self) -> float:
        """Units per second so far."""
        dt = self.elapsed
        return self.count / dt if dt > 0 else 0.0

    def eta(self) -> float | None:
        """Seconds left at the rate so far (None without a total or before the first step)."""
        if self.total is None or self.count == 0:
            return None
        return max(0.0, (self.total - self.count) / self.rate()) if self.rate() > 0 else None

    def line(self, note: str = "") -> str:
        t = self.elapsed
        if self.total:
            frac = min(1.0, self.count / self.total)
            bar = "#" * round(20 * frac)
            head = f"{self.what} [{bar:<20}] {self.count}/{self.total} {self.unit}"
            tail = f", ETA {eta_text(self.eta())}" if self.count < self.total else ""
        else:
            head, tail = f"{self.what}: {self.count} {self.unit}", ""
        rate = self.rate()
        rate_s = f"{rate:.3g} {self.unit}/s" if rate >= 1 or rate == 0 else f"{1 / rate:.3g} s per step"
        return f"{head} in {t:.1f} s ({rate_s}{tail}){' ' + note if note else ''}"

    def step(self, n: int = 1, note: str = "") -> None:
        self.count += n
        now = self._clock()
        final = self.total is not None and self.count >= self.total
        if not self.tty and not final and now - self._last < self.every_s:
            return
        self._last = now
        self._write(self.line(note), final)
        if final:
            self._finished = True

    def done(self, note: str = "") -> None:
        """The last line (once), whatever the count reached."""
        if self._finished:
            return
        self._finished = True
        self._write(self.line(note), True)

    def _write(self, text: str, final: bool) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
