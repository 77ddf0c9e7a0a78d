"""The problems ``parse_config`` finds in one ``wam`` node's options (shared by the driver's option tests)."""

from __future__ import annotations

from wamrt.config import parse_config
from wamrt.errors import ConfigError


def wam_option_problems(**options: object) -> list[str]:
    """Every problem of a config holding one ``wam`` node with *options*; [] when it parses."""
    try:
        parse_config({"nodes": [{"name": "wam-arm1", "kind": "wam", "options": options}]})
    except ConfigError as err:
        return err.problems
    return []
