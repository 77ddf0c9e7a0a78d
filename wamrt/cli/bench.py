"""``wamrt bench WHAT``: a benchmark, its figures printed and written as JSON with the host."""

from __future__ import annotations

import argparse

from wamrt.errors import WamrtError

from .common import fifo_priority, positive_float, positive_int


def cmd_bench(args: argparse.Namespace) -> int:
    import importlib
    import inspect

    bench = importlib.import_module(f"wamrt.bench.{args.what}")
    out = args.out or f"bench/results/{args.what}.json"
    kwargs: dict[str, object] = {"seconds": args.seconds} if args.seconds is not None else {}
    if args.count is not None:  # else the benchmark's own default (round trips, frames per round, ...)
        kwargs["count"] = args.count
    accepted = inspect.signature(bench.main).parameters
    for name in ("stress", "cpus", "wire", "setup", "fifo", "keep_awake"):
        value = getattr(args, name, None)
        if value is None or value is False:
            continue
        if name not in accepted:
            raise WamrtError(f"bench {args.what} has no --{name} option")
        kwargs[name] = value
    return int(bench.main(out=out, **kwargs))


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    bench = sub.add_parser("bench", help="run a benchmark, print its figures and write JSON")
    bench.add_argument(
        "what",
        choices=[
            "bus",
            "can_rtt",
            "control",
            "emulator",
            "ik",
            "physics",
            "loop",
            "oni",
            "learning",
            "tracker",
            "soak",
            "tracking",
        ],
    )
    bench.add_argument(
        "--count", type=positive_int, help="round trips (bus), frames per round (oni), ...: the benchmark's unit"
    )
    bench.add_argument("--seconds", type=positive_float, help="duration of the timed run (default: 3 s; loop: 60 s)")
    bench.add_argument("--out", help="JSON output file (default bench/results/WHAT.json)")
    bench.add_argument("--stress", choices=["none", "cpu"], help="loop, emulator: a busy process per core beside it")
    bench.add_argument(
        "--cpus", type=positive_int, metavar="N", help="loop, emulator: pin every process to the first N cores"
    )
    bench.add_argument("--wire", choices=["loose", "strict"], help="loop, emulator: the emulated bus's wire-time model")
    bench.add_argument(
        "--setup",
        choices=["in-process", "across-processes", "both"],
        help="loop, emulator: where the emulated arm runs (default both)",
    )
    bench.add_argument(
        "--fifo",
        type=fifo_priority,
        metavar="PRIO",
        help="loop: SCHED_FIFO priority of the loop and the emulator's threads (default 80 where "
        "permitted, as deployed; 0: none)",
    )
    bench.add_argument(
        "--keep-awake", action="store_true", help="loop, emulator: keep the cores awake meanwhile (wamrt idle-poll)"
    )
    bench.set_defaults(func=cmd_bench)
