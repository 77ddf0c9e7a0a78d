"""CLI hygiene: every command describes itself, shows its defaults, and takes -v after the command too."""

from __future__ import annotations

import argparse

import pytest

from wamrt.cli import build_parser, main


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name), sub
                yield from _commands(sub, (*path, name))


def test_every_command_has_a_description_and_verbose():
    commands = list(_commands(build_parser()))
    assert len(commands) >= 30
    for path, parser in commands:
        assert parser.description, f"wamrt {' '.join(path)} has no description"
        assert "--verbose" in parser._option_string_actions, f"wamrt {' '.join(path)}: no -v"


@pytest.mark.parametrize("argv", [["-v", "nodes"], ["nodes", "-v"], ["nodes", "--verbose"]])
def test_verbose_before_or_after_the_command(argv: list[str]):
    assert build_parser().parse_args(argv).verbose is True
    assert build_parser().parse_args(["nodes"]).verbose is False


def test_help_shows_the_defaults(capsys: pytest.CaptureFixture[str]):
    assert main(["topics", "--help"]) == 0
    out = capsys.readouterr().out
    assert "how long to watch (default: 2.0)" in out and "(default wamrt/**)" in out
    assert main(["experiment", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "simulations (users for table1) per row (default: 100)" in out
    assert out.count("(default:") >= 5 and "(default: None)" not in out
