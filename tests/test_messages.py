"""Message schemas: encodings name type and version, old and new readers interoperate."""

from __future__ import annotations

import msgspec

from wamrt.messages import Message, NodeState, Ping, encoding_of, message_type, parse_encoding


def test_encoding_names_type_and_version() -> None:
    assert encoding_of(NodeState) == "application/json;wamrt.NodeState/1"
    assert parse_encoding("application/json;wamrt.NodeState/1") == ("wamrt.NodeState", 1)
    assert parse_encoding("application/json") is None
    assert parse_encoding("text/plain;wamrt.NodeState/1") is None
    assert message_type("wamrt.Ping") is Ping


def test_payload_is_tagged_json() -> None:
    data = msgspec.json.encode(Ping(seq=3))
    assert msgspec.json.decode(data) == {"type": "Ping", "seq": 3, "t_ns": 0, "pad": ""}


def test_v1_payload_decodes_as_v2_and_back() -> None:
    class Probe(Message):
        seq: int

    v1 = msgspec.json.encode(Probe(seq=1))

    class ProbeV2(Message, tag="Probe"):
        VERSION = 2
        seq: int
        note: str = "default"

    assert msgspec.json.decode(v1, type=ProbeV2) == ProbeV2(seq=1)
    v2 = msgspec.json.encode(ProbeV2(seq=2, note="new"))
    assert msgspec.json.decode(v2, type=Probe) == Probe(seq=2)
    assert encoding_of(ProbeV2) == "application/json;wamrt.ProbeV2/2"
