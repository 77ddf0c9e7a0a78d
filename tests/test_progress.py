"""wamrt.progress: rate and ETA on stderr, redrawn on a terminal, rate-limited lines in a log."""

from __future__ import annotations

import io

from wamrt.progress import Progress, eta_text


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_eta_text():
    assert [eta_text(s) for s in (None, float("nan"), 4.4, 65, 3725)] == ["?", "?", "4 s", "1 min 05 s", "1 h 02 min"]


def test_log_lines_are_rate_limited_and_the_last_one_always_comes():
    clock, out = Clock(), io.StringIO()
    bar = Progress(10, "table 2", "rows", stream=out, every_s=5.0, clock=clock)
    for _ in range(9):
        clock.t += 1.0  # one row a second
        bar.step()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2  # after the first row, then after 5 s more
    assert lines[0] == "table 2 [##                  ] 1/10 rows in 1.0 s (1 rows/s, ETA 9 s)"
    assert "6/10 rows in 6.0 s" in lines[1] and "ETA 4 s" in lines[1]
    clock.t += 1.0
    bar.step(note="done")
    assert out.getvalue().splitlines()[-1] == "table 2 [####################] 10/10 rows in 10.0 s (1 rows/s) done"
    bar.done()  # the last line comes once
    assert len(out.getvalue().splitlines()) == 3


def test_unknown_total_and_slow_steps():
    clock, out = Clock(), io.StringIO()
    with Progress(None, "soak", stream=out, clock=clock) as bar:
        clock.t += 20.0
        bar.step()
    first, last = out.getvalue().splitlines()
    assert first == "soak: 1 steps in 20.0 s (20 s per step)" and last == first


def test_a_terminal_gets_one_redrawn_line():
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    clock, out = Clock(), Tty()
    bar = Progress(3, "fig. 10", stream=out, clock=clock)
    for _ in range(3):
        clock.t += 2.0
        bar.step()
    text = out.getvalue()
    assert text.count("\r\x1b[K") == 3 and text.endswith("(2 s per step)\n") and text.count("\n") == 1
