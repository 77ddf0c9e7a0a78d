"""``wamrt run`` (the daemon systemd starts), ``wamrt config check|show``, ``wamrt idle-poll``."""

from __future__ import annotations

import argparse
import sys

import msgspec

from wamrt.config import load_config, missing_files, unchecked_kinds
from wamrt.errors import ConfigError

from .common import DEPLOYED_CONFIG, config_path, host, load


def cmd_run(args: argparse.Namespace) -> int:
    return host(load(args.config), args.verbose)


def cmd_config_check(args: argparse.Namespace) -> int:
    """Every problem of the file, exit 1 if any. It runs no code the file names: a ``module:Class`` node kind is
    found, not imported (its class and options are checked when ``wamrt run`` starts it, and a note says so)."""
    from wamrt.errors import WamrtError
    from wamrt.session import daemon_config

    args.file = config_path(args.file)
    if args.file is None:
        raise WamrtError(f"config check: no config file: give FILE, set $WAMRT_CONFIG or install {DEPLOYED_CONFIG}")
    try:
        cfg = load_config(args.file)
        try:
            daemon_config(cfg.zenoh)  # the zenoh side too: config_file's JSON5, the raw options
        except WamrtError as err:
            raise ConfigError(args.file, [f"$.zenoh: {err}"]) from None
    except ConfigError as err:
        from wamrt.cli import one_line

        for problem in err.problems:
            print(one_line(f"{err.source}: {problem}"), file=sys.stderr)
        return 1
    for note in [*unchecked_kinds(cfg), *missing_files(cfg)]:
        print(f"{args.file}: note: {note}", file=sys.stderr)
    print(f"{args.file}: ok")
    return 0


def cmd_config_show(args: argparse.Namespace) -> int:
    cfg = load(args.file)
    print(msgspec.json.format(msgspec.json.encode(cfg)).decode())
    return 0


def cmd_idle_poll(args: argparse.Namespace) -> int:
    from wamrt import idlepoll

    return idlepoll.run(idlepoll.parse_cpus(args.cpus))


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    run = sub.add_parser("run", help="run the daemon (what systemd starts)")
    run.add_argument(
        "--config",
        metavar="FILE",
        help=f"config file (default: $WAMRT_CONFIG, else {DEPLOYED_CONFIG} if present, else built-in)",
    )
    run.set_defaults(func=cmd_run)

    config = sub.add_parser("config", help="check or show a configuration")
    csub = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    check = csub.add_parser("check", help="validate a config file, printing every error")
    check.add_argument("file", nargs="?", help=f"default: $WAMRT_CONFIG, else {DEPLOYED_CONFIG}")
    check.set_defaults(func=cmd_config_check)
    show = csub.add_parser("show", help="print the effective configuration as JSON")
    show.add_argument("file", nargs="?")
    show.set_defaults(func=cmd_config_show)

    idle = sub.add_parser(
        "idle-poll",
        help="keep the cores awake (SCHED_IDLE spinners): no cold wake-ups for the loop",
        description="See wamrt/idlepoll.py and docs/realtime.md: on a VM whose idle cores halt, "
        "a 500 Hz loop wakes to a cold core every cycle.",
    )
    idle.add_argument("--cpus", metavar="LIST", help="cores to keep awake, e.g. 0,1 (default: every usable one)")
    idle.set_defaults(func=cmd_idle_poll)
