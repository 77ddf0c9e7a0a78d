"""What the command groups share: loading the config, a tool session to the daemon, hosting a runtime, and the
typed argument values every command's options are parsed with.

Every numeric option of every command takes one of the types below (``tests/cli/test_cli_input.py`` checks that
no option takes a bare ``int`` or ``float``): a value out of range, not finite or not a number is a usage error,
one line naming the option and the value (``wamrt: error: experiment: argument --sims: expected an integer
>= 1, got '0'``), exit 2, before the command starts.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NoReturn

from wamrt.config import Config, load_config
from wamrt.logs import setup_logging

if TYPE_CHECKING:
    import zenoh  # imported by the commands that open a session, not by every `wamrt` call

EXIT_ERROR = 2


class DefaultsFormatter(argparse.HelpFormatter):
    """Help with every option's default shown, ``(default: X)``, unless its help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            not text
            or "default" in text
            or action.default in (None, False, argparse.SUPPRESS)
            or not (action.option_strings or action.nargs in ("?", "*"))
        ):
            return action.help
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, ``wamrt: error: COMMAND: MESSAGE``, exit 2 (its
    subcommands' parsers are of this class too: argparse makes them of their parent's), and whose help shows
    the defaults."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        where = self.prog.removeprefix("wamrt").strip()
        hint = f" (wamrt {where} --help)" if where else " (wamrt --help)"
        print(f"wamrt: error: {where + ': ' if where else ''}{message}{hint}", file=sys.stderr)
        raise SystemExit(EXIT_ERROR)

    def _get_values(self, action: argparse.Action, arg_strings: list[str]) -> Any:
        # Python 3.11's argparse drops a value of "--" (`--count=--`) and stores [] unchecked: check it as a value.
        if action.option_strings and action.nargs is None and arg_strings == ["--"]:
            return self._get_value(action, "--")
        return super()._get_values(action, arg_strings)


def _bad(expected: str, text: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")


@dataclass(frozen=True)
class IntRange:
    """An argument type: an integer in [*lo*, *hi*] (either bound may be open)."""

    lo: int | None = None
    hi: int | None = None

    @property
    def expected(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"an integer from {self.lo} to {self.hi}"
        if self.lo is not None:
            return f"an integer >= {self.lo}"
        return "an integer" if self.hi is None else f"an integer <= {self.hi}"

    def __call__(self, text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise _bad(self.expected, text) from None
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            raise _bad(self.expected, text)
        return value


@dataclass(frozen=True)
class FloatRange:
    """An argument type: a finite float in [*lo*, *hi*] (``(lo, hi]`` with *lo_open*); NaN and infinities never."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    what: str = "a finite number"

    @property
    def expected(self) -> str:
        bounds = []
        if self.lo is not None:
            bounds.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            bounds.append(f"<= {self.hi:g}")
        return self.what + (f" {' and '.join(bounds)}" if bounds else "")

    def __call__(self, text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise _bad(self.expected, text) from None
        if not math.isfinite(value):
            raise _bad(self.expected, text)
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            raise _bad(self.expected, text)
        if self.hi is not None and value > self.hi:
            raise _bad(self.expected, text)
        return value


def int_range(lo: int | None = None, hi: int | None = None) -> IntRange:
    return IntRange(lo, hi)


def float_range(
    lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, what: str = "a finite number"
) -> FloatRange:
    return FloatRange(lo, hi, lo_open, what)


positive_int = int_range(1)  # counts: messages, trials, simulations, updates, workers
non_negative_int = int_range(0)  # seeds (numpy's generators take no negative seed)
port = int_range(1, 65535)
fifo_priority = int_range(0, 99)  # SCHED_FIFO's range; 0: none
positive_float = float_range(0.0, lo_open=True)  # durations, timeouts, rates
non_negative_float = float_range(0.0)
finite_float = float_range()  # offsets
probability = float_range(0.0, 1.0, what="a probability")


@dataclass(frozen=True)
class IntList:
    """An argument type: comma-separated integers, each an *item* (``5,10,20``)."""

    item: IntRange = positive_int

    def __call__(self, text: str) -> list[int]:
        parts = [p.strip() for p in text.split(",")]
        if not text.strip() or any(not p for p in parts):
            raise _bad(f"comma-separated integers like 5,10,20, each {self.item.expected}", text)
        try:
            return [self.item(p) for p in parts]
        except argparse.ArgumentTypeError as err:
            raise argparse.ArgumentTypeError(f"in {text!r}: {err}" if len(parts) > 1 else str(err)) from None


def int_list(item: IntRange = positive_int) -> IntList:
    return IntList(item)


def skill(text: str) -> str | float:
    """An argument type: a synthetic user's skill, a preset's name or a familiarity from 0 to 1."""
    from wamrt.backends.user.options import SKILL_PRESETS, skill_error, skill_value

    value = skill_value(text)
    if skill_error(value) is not None:
        raise _bad(f"a preset ({', '.join(SKILL_PRESETS)}) or a familiarity from 0 to 1", text)
    return value


def key_chunk(text: str) -> str:
    """An argument type: one chunk of a key expression (a rig or an arm name: no '/', no wildcards)."""
    from wamrt.config import is_key_chunk

    if not is_key_chunk(text):
        raise _bad("a name of letters, digits, '_', '-', '.'", text)
    return text


def key_expr(key: str, what: str) -> str:
    """*key* if zenoh accepts it as a key expression, else a :class:`~wamrt.errors.WamrtError` saying why (in
    zenoh's words, without the Rust source location zenoh appends)."""
    import zenoh

    from wamrt.errors import WamrtError
    from wamrt.session import zenoh_error_text

    try:
        zenoh.KeyExpr(key)
    except zenoh.ZError as err:
        reason = zenoh_error_text(err)
        reason = reason.split("`: ", 1)[1] if reason.startswith("Invalid Key Expr `") and "`: " in reason else reason
        raise WamrtError(f"{what}: invalid key expression {key!r}: {reason.rstrip('.')}") from None
    return key


# Where the daemon's unit reads its config (deploy/wamrt.service): the tools look there too.
DEPLOYED_CONFIG = "/etc/wamrt/wamrt.toml"


def config_path(path: str | None) -> str | None:
    """Which config a command uses: *path* (``--config``), else ``$WAMRT_CONFIG``, else the deployed
    ``/etc/wamrt/wamrt.toml`` if there is one, else None (the built-in settings)."""
    if path:
        return path
    if env := os.environ.get("WAMRT_CONFIG"):
        return env
    return DEPLOYED_CONFIG if os.path.isfile(DEPLOYED_CONFIG) else None


def load(path: str | None) -> Config:
    """The config :func:`config_path` picks (the built-in one when none)."""
    return load_config(config_path(path))


def tool_bus(args: argparse.Namespace) -> tuple[Config, zenoh.Config]:
    """The config (``--config``) and the zenoh config of a tool session to its daemon (``--connect``)."""
    from wamrt.session import tool_config

    cfg = load(args.config)
    return cfg, tool_config(cfg.zenoh, args.connect or None)


def add_tool_options(sp: argparse.ArgumentParser) -> None:
    """``--config`` and ``--connect``: how a tool finds the daemon."""
    sp.add_argument(
        "--config",
        metavar="FILE",
        help=f"config file (default: $WAMRT_CONFIG, else {DEPLOYED_CONFIG} if present, else built-in)",
    )
    sp.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint of the daemon")


def host(cfg: Config, verbose: bool) -> int:
    """Run a runtime hosting *cfg*'s nodes until SIGTERM/SIGINT; its exit code."""
    from wamrt.runtime import Runtime
    from wamrt.session import init_zenoh_logging

    setup_logging(cfg.runtime.log_level, verbose=verbose)
    init_zenoh_logging()

    async def main() -> int:
        return await Runtime(cfg).run()

    return asyncio.run(main())
