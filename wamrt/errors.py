"""Errors that wamrt reports to its users as one clear line (the CLI prints them without a traceback)."""

from __future__ import annotations


class WamrtError(Exception):
    """An error the user can act on: bad input, unreachable peer, missing resource."""


class ConfigError(WamrtError):
    """A configuration that does not validate; carries every problem found, each naming its path."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = list(problems)
        first = self.problems[0] if self.problems else "invalid configuration"
        more = f" (and {len(self.problems) - 1} more)" if len(self.problems) > 1 else ""
        super().__init__(f"{source}: {first}{more}")

    def report(self) -> str:
        """Every problem on its own line, prefixed with the source it came from."""
        return "\n".join(f"{self.source}: {p}" for p in self.problems)
