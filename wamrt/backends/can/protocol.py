"""The socketcand ASCII protocol (linux-can/socketcand ``doc/protocol.md``): framing, ``send``, ``frame``.

Every message is ``< ... >`` on one TCP stream. A client sends ``< send ID LEN B0 B1 ... >`` (hex; an ID of
exactly 8 hex digits is extended); the server pushes ``< frame ID SECS.USECS DATA >`` with the ID as
``%03X`` (standard) or ``%08X`` (extended) and DATA as contiguous upper-case hex, as socketcand's
``state_raw.c`` writes it and python-can's client parses it.
"""

from __future__ import annotations

import can

MAX_COMMAND = 256  # longest command accepted (``< send 1FFFFFFF 8 FF FF FF FF FF FF FF FF >`` is 40 chars)
_HEX = frozenset("0123456789abcdefABCDEF")


class ProtocolError(ValueError):
    """A command the server cannot act on; its text goes back to the client as ``< error TEXT >``."""


def _hex(token: str, what: str, max_digits: int) -> int:
    if not token or len(token) > max_digits or not _HEX.issuperset(token):
        raise ProtocolError(f"bad {what} {token!r}: expected 1 to {max_digits} hex digits")
    return int(token, 16)


def parse_send(args: list[str]) -> can.Message:
    """The frame of ``< send ID LEN B0 ... >``, given the tokens after ``send``."""
    if len(args) < 2:
        raise ProtocolError("send needs an ID and a length: send ID LEN B0 B1 ...")
    ident, length, data = args[0], args[1], args[2:]
    extended = len(ident) == 8
    arbitration_id = _hex(ident, "ID", 8)
    if extended and arbitration_id > 0x1FFFFFFF:
        raise ProtocolError(f"extended ID {ident} exceeds 1FFFFFFF")
    if not extended and (len(ident) > 3 or arbitration_id > 0x7FF):
        raise ProtocolError(f"ID {ident!r} is neither standard (up to 7FF) nor 8-digit extended")
    dlc = _hex(length, "length", 1)
    if dlc > 8:
        raise ProtocolError(f"length {dlc} exceeds 8 for a classic CAN frame")
    if len(data) != dlc:
        raise ProtocolError(f"length {dlc} but {len(data)} data bytes")
    payload = bytearray(_hex(b, "data byte", 2) for b in data)
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=payload, dlc=dlc)


def parse_send_frame(args: list[str]) -> tuple[int, bytes] | can.Message:
    """:func:`parse_send`, with a standard data frame returned as ``(can_id, data)`` (the hub's cheap path)."""
    if len(args) >= 2 and len(args[0]) <= 3 and len(args[1]) == 1:
        try:
            can_id, dlc = int(args[0], 16), int(args[1], 16)
            data = bytes([int(b, 16) for b in args[2:]])
        except ValueError:
            pass  # parse_send says what is wrong
        else:
            if can_id <= 0x7FF and dlc <= 8 and len(data) == dlc and all(len(b) <= 2 for b in args[2:]):
                return can_id, data
    return parse_send(args)


def format_frame(msg: can.Message) -> bytes | None:
    """The ``< frame ... >`` line for *msg*, or None for what the line cannot carry (error, remote, FD)."""
    if msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
        return None
    ident = f"{msg.arbitration_id & 0x1FFFFFFF:08X}" if msg.is_extended_id else f"{msg.arbitration_id & 0x7FF:03X}"
    secs, usecs = divmod(round(msg.timestamp * 1_000_000), 1_000_000)
    return f"< frame {ident} {secs}.{usecs:06d} {msg.data.hex().upper()} >".encode("ascii")


def format_raw_frames(frames: list[tuple[int, bytes]], stamp: float) -> bytes:
    """The ``< frame ... >`` lines of standard data frames given as (can_id, data), all stamped *stamp*."""
    secs, usecs = divmod(round(stamp * 1_000_000), 1_000_000)
    when = b"%d.%06d" % (secs, usecs)
    return b"".join([b"< frame %03X %s %s >" % (i & 0x7FF, when, d.hex().upper().encode()) for i, d in frames])


def reply(text: str) -> bytes:
    """``< text >`` as bytes (``ok``, ``hi``, ``echo``, ``error ...``); brackets in *text* become ()."""
    text = text.replace("<", "(").replace(">", ")").replace("\n", " ")
    return f"< {text} >".encode("ascii", "replace")


class CommandSplitter:
    """Cuts a byte stream into ``< ... >`` commands, each returned as its whitespace-separated tokens.

    Framing problems (bytes outside ``< >``, an over-long command, non-ASCII text) come back as
    :class:`ProtocolError` items in the same list, in stream order, and the splitter resynchronises on the
    next ``<``.
    """

    def __init__(self, max_command: int = MAX_COMMAND) -> None:
        self._buf = bytearray()
        self._max = max_command

    @property
    def pending(self) -> bool:
        """Whether part of a command is buffered (the next read continues it)."""
        return bool(self._buf)

    def feed(self, data: bytes) -> list[list[str] | ProtocolError]:
        buf = self._buf
        buf += data
        out: list[list[str] | ProtocolError] = []
        pos = 0
        while True:
            start = buf.find(b"<", pos)
            stray = buf[pos:] if start < 0 else buf[pos:start]
            if stray.strip():
                out.append(ProtocolError(f"ignored bytes outside brackets: {bytes(stray[:40])!r}"))
            if start < 0:
                pos = len(buf)
                break
            end = buf.find(b">", start + 1)
            if end < 0:
                if len(buf) - start > self._max:
                    out.append(ProtocolError(f"command longer than {self._max} bytes without '>'"))
                    pos = len(buf)
                else:
                    pos = start
                break
            nested = buf.find(b"<", start + 1, end)
            if nested >= 0:  # an unterminated command followed by another one: drop the first
                out.append(ProtocolError(f"unterminated command {bytes(buf[start:nested][:40])!r}"))
                pos = nested
                continue
            body = bytes(buf[start + 1 : end])
            pos = end + 1
            if len(body) > self._max:
                out.append(ProtocolError(f"command longer than {self._max} bytes"))
                continue
            try:
                tokens = body.decode("ascii").split()
            except UnicodeDecodeError:
                out.append(ProtocolError("command is not ASCII"))
                continue
            out.append(tokens if tokens else ProtocolError("empty command"))
        del buf[:pos]
        return out
