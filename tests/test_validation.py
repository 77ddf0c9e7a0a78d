"""Every validation error is reported with its path, all at once."""

from __future__ import annotations

import msgspec
import pytest

from wamrt.errors import ConfigError
from wamrt.validation import collect_errors, convert


class Can(msgspec.Struct, forbid_unknown_fields=True):
    channel: str = "can0"
    bitrate: int = 1_000_000


class Arm(msgspec.Struct, forbid_unknown_fields=True):
    name: str
    can: Can = msgspec.field(default_factory=Can)


class Rig(msgspec.Struct, forbid_unknown_fields=True):
    arms: list[Arm] = []
    rate_hz: float = 500.0
    limits: dict[str, float] = {}

    def __post_init__(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError("rate_hz must be positive")


def test_nested_type_error_names_the_path() -> None:
    errors = collect_errors({"arms": [{"name": "left", "can": {"channel": 3}}]}, Rig)
    assert errors == ["$.arms[0].can.channel: expected str, got int"]


def test_every_error_is_reported_not_just_the_first() -> None:
    data = {
        "arms": [{"name": "left", "can": {"channel": 3}}, {"can": {"bitrate": "fast"}}],
        "rate_hz": "x",
        "limits": {"j1": "big"},
        "colour": "red",
    }
    errors = collect_errors(data, Rig)
    assert "$.arms[0].can.channel: expected str, got int" in errors
    assert "$.arms[1]: missing required field `name`" in errors
    assert "$.arms[1].can.bitrate: expected int, got str" in errors
    assert "$.rate_hz: expected float, got str" in errors
    assert "$.limits.j1: expected float, got str" in errors
    assert any(e.startswith("$.colour: unknown field") for e in errors)
    assert len(errors) == 6


def test_unknown_field_suggests_the_close_match() -> None:
    (err,) = collect_errors({"arms": [{"name": "a", "can": {"chanel": "can0"}}]}, Rig)
    assert err == "$.arms[0].can.chanel: unknown field (did you mean `channel`?)"


def test_post_init_checks_are_reported_at_the_struct() -> None:
    assert collect_errors({"rate_hz": -1.0}, Rig) == ["$: rate_hz must be positive"]


def test_int_is_accepted_for_float_and_valid_data_converts() -> None:
    rig = convert({"rate_hz": 250, "arms": [{"name": "left"}]}, Rig, "test")
    assert rig.rate_hz == 250.0 and rig.arms[0].can.channel == "can0"


def test_convert_raises_config_error_with_all_problems() -> None:
    with pytest.raises(ConfigError) as info:
        convert({"rate_hz": "x", "arms": 3}, Rig, "rig.toml")
    assert info.value.problems == ["$.arms: expected array, got int", "$.rate_hz: expected float, got str"]
    assert info.value.report().splitlines()[0] == "rig.toml: $.arms: expected array, got int"
