"""The ``wamrt`` command line: the daemon, monitoring tools, config checks, benchmarks and the demo.

One module per command group, each with its ``add_parsers``; :mod:`.common` holds what they share.

Errors are one clear line on stderr (``wamrt: error: ...``); ``--verbose`` adds tracebacks and debug logs. A usage
error (an option's value out of range, :mod:`.common`'s argument types) and an invalid config exit 2, and so does
an error the user can act on (a :class:`~wamrt.errors.WamrtError`, a file that cannot be read or written);
``internal error`` (exit 1) is kept for wamrt's own bugs.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import traceback
from collections.abc import Sequence
from typing import Any

from wamrt import __version__
from wamrt.errors import ConfigError, WamrtError

from . import bag, bench, daemon, demo, emulator, experiment, monitor, oni, operate, samples, view
from . import record as skeleton
from .common import EXIT_ERROR, Parser


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="wamrt", description="Runtime for Barrett WAM arms that learn from people.")
    p.add_argument("--version", action="version", version=f"wamrt {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logs and tracebacks")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in (daemon, monitor, bag, view, operate, bench, emulator, demo, experiment, oni, samples, skeleton):
        group.add_parsers(sub)
    _every_command(sub)
    return p


def _every_command(sub: argparse._SubParsersAction[Any]) -> None:
    """What every (sub)command gets: a description (its one-line help, where it has none of its own) and
    ``-v/--verbose`` after the command too (``wamrt echo KEY -v``; SUPPRESS: it never resets the global one)."""
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, parser in sub.choices.items():
        if not parser.description and helps.get(name):
            parser.description = helps[name]
        if "--verbose" not in parser._option_string_actions:
            parser.add_argument(
                "-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help="debug logs and tracebacks"
            )
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                _every_command(action)


def one_line(text: str) -> str:
    """*text* on one line: a newline or another control character (from a file's data, a value typed) escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exit_:  # a usage error (already printed: one line, exit 2), --help, --version
        return exit_.code if isinstance(exit_.code, int) else EXIT_ERROR
    try:
        return int(args.func(args) or 0)
    except ConfigError as err:
        for problem in err.problems or [str(err)]:  # one line each
            print(one_line(f"{err.source}: {problem}"), file=sys.stderr)
        return EXIT_ERROR
    except WamrtError as err:
        if args.verbose:
            traceback.print_exc()
        print(f"wamrt: error: {one_line(str(err))}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        raise  # stdout closed by the reader (`| head`): entry() exits quietly
    except OSError as err:  # a path that is not there, not allowed, not a directory ...: the user's to fix
        if args.verbose:
            traceback.print_exc()
        where = f"{err.filename}: " if err.filename else ""
        print(f"wamrt: error: {one_line(where + str(err.strerror or err))}", file=sys.stderr)
        return EXIT_ERROR
    except Exception as err:
        if args.verbose:
            traceback.print_exc()
        print(
            f"wamrt: internal error: {type(err).__name__}: {err} (run with --verbose for the traceback)",
            file=sys.stderr,
        )
        return 1


def entry() -> None:
    """The console script: :func:`main`, then exit without interpreter finalization.

    Everything wamrt opened is closed by then (zenoh sessions, CAN buses, files flushed). Finalizing the
    interpreter would still race zenoh's native threads, which drop Python objects late and abort the
    process ("FATAL: exception not rethrown") when Python has begun to shut down; a clean exit code
    matters (systemd, scripts), so the process ends here.
    """
    try:
        code = main()
    except BrokenPipeError:
        code = 0
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    logging.shutdown()
    os._exit(code)


if __name__ == "__main__":
    entry()
