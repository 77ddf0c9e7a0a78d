"""A decoder plugin for the ``zenoh`` command line (package zenoh-cli): ``--decoder wamrt``.

It checks each payload against the wamrt schema its ``type`` tag names and prints one line of JSON, or
a one-line note saying why the payload is not a valid wamrt message.
"""

from __future__ import annotations

import msgspec

from wamrt.messages import message_type


def decode(key: str, value: bytes) -> str:
    try:
        tag = msgspec.json.decode(value, type=dict).get("type")
    except msgspec.DecodeError as err:
        return f"# {key}: not JSON ({err})"
    cls = message_type(f"wamrt.{tag}") if isinstance(tag, str) else None
    if cls is None:
        return f"# {key}: not a wamrt message (type {tag!r})"
    try:
        return msgspec.json.encode(msgspec.json.decode(value, type=cls)).decode()
    except msgspec.ValidationError as err:
        return f"# {key}: invalid wamrt.{tag}: {err}"
