"""Sessions of the bus recorded to MCAP and read back (``wamrt bag``; the format choices: docs/recording.md).

A recording holds every wamrt message seen on some key expressions: one MCAP channel per key (topic = the
zenoh key), message encoding ``json`` (the payload as it came over the wire), the schema of each message
type as JSON Schema (schema encoding ``jsonschema``, name ``wamrt.<Type>``), log and publish time the
receive time in nanoseconds since the Unix epoch (taken on zenoh's thread as the sample arrives, so the
time the recorder spends writing never shifts it), and a ``wamrt`` metadata record (rig, version, command).

Crash safety: :class:`BagWriter` writes the file under its own name, chunk by chunk, and hands every chunk to
the operating system as soon as it is closed (a few KiB, or a second's worth of messages, whichever comes
first; fsync'ed at most once a second). The schema and channel records go into the chunk of their first
message. A recorder killed at any point (SIGKILL, power loss after the last fsync) leaves a file whose
complete chunks a streaming reader reads; only the summary and the footer are missing, and
:class:`BagReader` says the file is incomplete and why.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import stat
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import msgspec
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from wamrt import __version__
from wamrt.errors import WamrtError
from wamrt.files import fsync_dir
from wamrt.messages import Message as WamrtMessage
from wamrt.messages import message_type, type_name

if TYPE_CHECKING:
    import zenoh

    from wamrt.bus import Handler, Publisher, Received

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
METADATA_NAME = "wamrt"  # rig, wamrt version, command, key expressions: written first
STATS_METADATA_NAME = "wamrt.stats"  # what the recorder counted (dropped, undecodable): written last
ENCODING_KEY = "wamrt.encoding"  # channel metadata: the zenoh encoding the messages came with
CHUNK_BYTES = 64 * 1024  # a chunk is closed (and handed to the OS) at this many bytes of messages ...
CHUNK_SECONDS = 1.0  # ... or when its first message is this old, whichever comes first
SYNC_SECONDS = 1.0  # fsync at most this often (a chunk handed to the OS survives SIGKILL; fsync: power loss)
MAX_PENDING = 100_000  # messages received and not yet written: more are dropped (counted, said)
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8  # a message record's opcode, length, channel, sequence, two times


class BagError(WamrtError):
    """A recording that cannot be written or read: its path, and what is wrong."""


# -- schemas --------------------------------------------------------------------------------------------


def json_schema(cls: type[WamrtMessage]) -> bytes:
    """The JSON Schema of a message type, its own object at the root (``properties``, ``required``) and the
    types it refers to under ``$defs`` (msgspec's schema refers to the root type through ``$ref``, which
    tools that list a schema's fields do not all follow)."""
    doc = msgspec.json.schema(cls)
    defs: dict[str, Any] = doc.get("$defs", {})
    root = dict(defs.get(cls.__name__, doc))
    others = {k: v for k, v in defs.items() if k != cls.__name__}
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", **root}
    if others:
        schema["$defs"] = others
    text = json.dumps(schema, sort_keys=False, separators=(",", ":"))
    # A reference to the root type itself (a recursive message) points at the root now.
    return text.replace(f'"#/$defs/{cls.__name__}"', '"#"').encode()


# -- writing ------------------------------------------------------------------------------------------


def check_target(path: str | os.PathLike[str], force: bool = False) -> Path:
    """*path* if a recording may be written there: its directory exists, and it is not there yet (or *force*
    and it is a regular file, which the recording replaces). Raises :class:`BagError` saying why not."""
    p = Path(path)
    parent = p.parent
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise BagError(f"{p}: the directory {parent} {what} (create it first)")
    if p.is_dir():
        raise BagError(f"{p}: is a directory")
    if (p.exists() or p.is_symlink()) and not force:
        raise BagError(f"{p}: exists already (give --force to replace it, or another name)")
    if p.exists() and not stat.S_ISREG(p.stat().st_mode):
        raise BagError(f"{p}: not a regular file; a recording replaces only a file")
    return p


class BagWriter:
    """An MCAP file being recorded: messages are added as they come, chunks closed by size and age.

    The file is created exclusively under its own name (never an existing file; with *force* an existing one
    is removed first) and locked (``flock``) while it is written, so a reader can tell a recording in progress
    from one whose recorder died (:attr:`BagReader.locked`)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: dict[str, str],
        *,
        force: bool = False,
        chunk_bytes: int = CHUNK_BYTES,
        chunk_seconds: float = CHUNK_SECONDS,
        sync_seconds: float = SYNC_SECONDS,
    ) -> None:
        self.path = check_target(path, force)
        if force and self.path.exists():
            self.path.unlink()
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC
        try:
            fd = os.open(self.path, flags, 0o640)
        except FileExistsError:  # made meanwhile by another recorder
            raise BagError(f"{self.path}: exists already (give --force to replace it, or another name)") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self._f: IO[bytes] = os.fdopen(fd, "wb")
        except BaseException:
            os.close(fd)
            raise
        self._chunk_bytes = chunk_bytes
        self._chunk_seconds = chunk_seconds
        self._sync_seconds = sync_seconds
        # Chunks are closed here (flush()), never by the library: its threshold is past anything we reach.
        self._w = Writer(self._f, chunk_size=1 << 62, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=f"wamrt/{__version__}; {LIBRARY_IDENTIFIER}")
        self._w.add_metadata(METADATA_NAME, metadata)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self._pending = 0  # bytes of messages in the open chunk
        self._opened_at: float | None = None  # monotonic time of the open chunk's first message
        self._synced = time.monotonic()
        self.messages = 0
        self.chunks = 0
        self.finished = False
        self._w.flush()
        os.fsync(self._f.fileno())
        fsync_dir(self.path.parent)  # the file's name is durable from the start

    @property
    def channels(self) -> int:
        return len(self._channels)

    def _channel(self, key: str, cls: type[WamrtMessage], encoding: str) -> int:
        name = type_name(cls)
        channel = self._channels.get((key, name))
        if channel is None:
            schema = self._schemas.get(name)
            if schema is None:
                schema = self._schemas[name] = self._w.register_schema(name, SCHEMA_ENCODING, json_schema(cls))
            meta = {ENCODING_KEY: encoding} if encoding else {}
            channel = self._channels[(key, name)] = self._w.register_channel(key, MESSAGE_ENCODING, schema, meta)
            self._sequence[channel] = 0
        return channel

    def add(self, key: str, msg: WamrtMessage, payload: bytes, log_time_ns: int, encoding: str = "") -> None:
        """Add one message received on *key* (its raw JSON *payload*), then close the chunk if it is full."""
        channel = self._channel(key, type(msg), encoding)
        self._sequence[channel] += 1
        self._w.add_message(channel, log_time_ns, payload, log_time_ns, self._sequence[channel])
        self.messages += 1
        self._pending += len(payload) + _MESSAGE_OVERHEAD
        if self._opened_at is None:
            self._opened_at = time.monotonic()
        if self._pending >= self._chunk_bytes:
            self.flush()

    def due_in(self) -> float | None:
        """Seconds until the open chunk is old enough to be closed (0: now), None when none is open."""
        if self._opened_at is None:
            return None
        return max(0.0, self._opened_at + self._chunk_seconds - time.monotonic())

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS (fsync'ed too, if the last fsync is a second old)."""
        if self._opened_at is None:
            return
        self._w.flush()  # the chunk and its message indexes, written and flushed
        self.chunks += 1
        self._pending, self._opened_at = 0, None
        if time.monotonic() - self._synced >= self._sync_seconds:
            os.fsync(self._f.fileno())
            self._synced = time.monotonic()

    def finish(self, stats: dict[str, str] | None = None) -> Path:
        """Write the last chunk, *stats* (a metadata record), the summary and the footer; fsync and close."""
        if self.finished:
            return self.path
        self.flush()
        if stats:
            self._w.add_metadata(STATS_METADATA_NAME, stats)
        self._w.finish()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()  # the lock goes with it
        self.finished = True
        return self.path

    def close_unfinished(self) -> None:
        """Stop without the summary (an error while recording): what was written stays, readable as a
        crashed recording is."""
        if not self.finished and not self._f.closed:
            with contextlib.suppress(OSError):
                self._f.flush()
            self._f.close()


def now_ns_clock() -> Callable[[], int]:
    """A clock of nanoseconds since the Unix epoch that never goes back: the wall clock when it was made,
    then the monotonic clock's progress (a wall-clock step during a recording does not reorder it)."""
    wall0, mono0 = time.time_ns(), time.monotonic_ns()
    return lambda: wall0 + (time.monotonic_ns() - mono0)


class Arrivals:
    """Messages handed over from zenoh's threads, stamped as they arrive, waiting to be written; at most
    *maxsize* wait (more are dropped, counted: the writer is too slow)."""

    def __init__(self, loop: Any, clock: Callable[[], int], maxsize: int = MAX_PENDING) -> None:
        import asyncio

        self._loop = loop
        self._clock = clock
        self._maxsize = maxsize
        self._items: deque[tuple[int, Received[Any]]] = deque()
        self._lock = threading.Lock()
        self._wake_pending = False
        self.event = asyncio.Event()
        self.dropped = 0
        self.closed = False

    def put(self, r: Received[Any]) -> None:  # zenoh thread
        t = self._clock()
        with self._lock:
            if self.closed:
                return
            if len(self._items) >= self._maxsize:
                self.dropped += 1
                return
            self._items.append((t, r))
            if self._wake_pending:
                return
            self._wake_pending = True
        with contextlib.suppress(RuntimeError):  # the loop has closed
            self._loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        with self._lock:
            self._wake_pending = False
        self.event.set()

    def close(self) -> None:
        """Take no more messages (those waiting stay, for :meth:`take`)."""
        with self._lock:
            self.closed = True

    def take(self) -> list[tuple[int, Received[Any]]]:
        with self._lock:
            items = list(self._items)
            self._items.clear()
        self.event.clear()
        return items


@dataclass
class RecordResult:
    path: Path
    messages: int = 0
    channels: int = 0
    chunks: int = 0
    dropped: int = 0
    undecodable: int = 0
    seconds: float = 0.0


def key_exprs_without_overlap(exprs: list[str]) -> list[str]:
    """*exprs* without those another one includes (they would record every message twice); two that only
    intersect are a :class:`BagError` (the messages on both would be recorded twice)."""
    import zenoh

    kept: list[str] = []
    for e in dict.fromkeys(exprs):
        ke = zenoh.KeyExpr(e)
        if any(zenoh.KeyExpr(k).includes(ke) for k in kept):
            continue
        kept = [k for k in kept if not ke.includes(zenoh.KeyExpr(k))]
        for k in kept:
            if ke.intersects(zenoh.KeyExpr(k)):
                raise BagError(
                    f"key expressions {k!r} and {e!r} overlap: a message on both would be recorded twice "
                    "(give one expression that covers both)"
                )
        kept.append(e)
    return kept


async def record(
    zcfg: zenoh.Config,
    key_exprs: list[str],
    path: str | os.PathLike[str],
    metadata: dict[str, str],
    *,
    stop: Any,
    seconds: float | None = None,
    count: int | None = None,
    force: bool = False,
    chunk_bytes: int = CHUNK_BYTES,
    chunk_seconds: float = CHUNK_SECONDS,
    say: Callable[[str], None] = lambda line: None,
    progress_every_s: float = 10.0,
) -> RecordResult:
    """Record every wamrt message on *key_exprs* to *path* until *stop* (an ``asyncio.Event``) is set, after
    *seconds*, or after *count* messages; the file is finished (summary, footer) whichever ends it. *say*
    gets the progress lines and the drops as they happen."""
    import asyncio

    from wamrt.bus import Bus

    exprs = key_exprs_without_overlap(key_exprs)
    check_target(path, force)  # before connecting: a bad path is said at once
    loop = asyncio.get_running_loop()
    started = loop.time()
    async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
        writer = BagWriter(path, metadata, force=force, chunk_bytes=chunk_bytes, chunk_seconds=chunk_seconds)
        arrivals = Arrivals(loop, now_ns_clock())
        handlers: list[Handler[Any]] = [bus.on(e, None, arrivals.put) for e in exprs]
        say(f"recording {' '.join(exprs)} to {writer.path} (Ctrl-C to stop)")
        said_dropped = 0
        next_progress = started + progress_every_s
        end = None if seconds is None else started + seconds

        def write(items: list[tuple[int, Received[Any]]]) -> None:
            for t, r in items:
                if count is not None and writer.messages >= count:
                    return
                writer.add(r.key, r.msg, r.payload, t, r.encoding)

        try:
            while not stop.is_set() and (count is None or writer.messages < count):
                now = loop.time()
                if end is not None and now >= end:
                    break
                waits = [w for w in (writer.due_in(), None if end is None else end - now) if w is not None]
                if not arrivals.event.is_set():
                    stopped = asyncio.ensure_future(stop.wait())
                    arrived = asyncio.ensure_future(arrivals.event.wait())
                    try:
                        await asyncio.wait(
                            {stopped, arrived}, timeout=min(waits) if waits else None, return_when="FIRST_COMPLETED"
                        )
                    finally:
                        stopped.cancel()
                        arrived.cancel()
                write(arrivals.take())
                due = writer.due_in()
                if due is not None and due <= 0:
                    writer.flush()
                if arrivals.dropped > said_dropped:
                    say(f"{arrivals.dropped - said_dropped} message(s) dropped (the writer is too slow)")
                    said_dropped = arrivals.dropped
                if loop.time() >= next_progress:
                    say(f"{writer.messages} messages on {writer.channels} channel(s) so far")
                    next_progress = loop.time() + progress_every_s
            for h in handlers:
                h.close()
            arrivals.close()
            write(arrivals.take())  # what arrived before the handlers closed
            result = RecordResult(
                writer.path,
                messages=writer.messages,
                channels=writer.channels,
                dropped=arrivals.dropped,
                undecodable=sum(h.undecodable for h in handlers),
                seconds=loop.time() - started,
            )
            writer.finish(
                {
                    "messages": str(result.messages),
                    "dropped": str(result.dropped),
                    "undecodable": str(result.undecodable),
                    "seconds": f"{result.seconds:.3f}",
                }
            )
            result.chunks = writer.chunks
            return result
        finally:
            writer.close_unfinished()


# -- reading ------------------------------------------------------------------------------------------


class _Truncated(Exception):
    """The file ended inside a record."""


class _ExactReader:
    """A file whose ``read(n)`` gives *n* bytes or none at the end; fewer is the end of a truncated file."""

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self.offset = 0

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if n > 0 and 0 < len(data) < n:
            raise _Truncated()
        self.offset += len(data)
        return data


@dataclass
class BagMessage:
    """One message of a recording, with its channel (topic, encoding, metadata) and schema."""

    channel: Channel
    schema: Schema | None
    log_time: int
    publish_time: int
    sequence: int
    data: bytes

    @property
    def topic(self) -> str:
        return self.channel.topic

    @property
    def type_name(self) -> str:
        return self.schema.name if self.schema is not None else ""


def _open_regular(path: Path) -> IO[bytes]:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise BagError(f"{path}: no such file") from None
    except OSError as err:
        raise BagError(f"{path}: {err.strerror or err}") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise BagError(f"{path}: not a regular file (a recording is an MCAP file)")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


class BagReader:
    """Reads a recording from its start to its end, chunk by chunk, without seeking: a crashed recording
    (no summary, no footer, a chunk cut short) gives every message of its complete chunks.

    :meth:`messages` yields them in file order; after it, :attr:`complete` says whether the file ended with
    its footer and :attr:`problem` why not. :attr:`metadata` holds the metadata records read, by name."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.complete = False
        self.problem: str | None = None
        self.header: Header | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.chunks = 0
        self.size = 0
        self.locked = False  # a recorder has the file open (recording now): it is not finished yet

    def _check_lock(self, f: IO[bytes]) -> None:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                self.locked = True
        else:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def _open(self) -> tuple[IO[bytes], _ExactReader, Iterator[Any]]:
        """The file, opened and past its magic bytes and header; :class:`BagError` if it is no MCAP file."""
        f = _open_regular(self.path)
        try:
            self.size = os.fstat(f.fileno()).st_size
            self._check_lock(f)
            src = _ExactReader(f)
            records = StreamReader(src, emit_chunks=True).records  # type: ignore[arg-type]
            try:
                first = next(records)
            except (McapError, _Truncated, struct.error, StopIteration, UnicodeDecodeError):
                raise BagError(f"{self.path}: not an MCAP file (it does not begin with MCAP's magic bytes)") from None
            if not isinstance(first, Header):
                raise BagError(f"{self.path}: not an MCAP file (no header record after the magic bytes)")
            self.header = first
            return f, src, records
        except BaseException:
            f.close()
            raise

    def check(self) -> None:
        """Open the file and read its header: :class:`BagError` if it is missing or no MCAP file."""
        f, _, _ = self._open()
        f.close()

    def messages(self) -> Generator[BagMessage, None, None]:
        f, src, records = self._open()
        with f:
            yield from self._records(records, src)

    def _records(self, records: Iterator[Any], src: _ExactReader) -> Iterator[BagMessage]:
        while True:
            at = src.offset
            try:
                record = next(records)
            except StopIteration:
                self.complete = True
                return
            except (EndOfFile, _Truncated):
                self.problem = f"the file ends inside a record at byte {at} (the recorder did not finish it)"
                if at >= self.size:
                    self.problem = "the file ends without its summary and footer (the recorder did not finish it)"
                return
            except (McapError, struct.error, UnicodeDecodeError, ValueError) as err:
                self.problem = f"damaged record at byte {at}: {err}"
                return
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as err:  # a chunk that does not decompress or check: damage, reading stops
                    self.problem = f"damaged chunk at byte {at}: {type(err).__name__}: {err}"
                    return
                self.chunks += 1
                for r in inner:
                    msg = self._one(r)
                    if msg is not None:
                        yield msg
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, DataEnd | Footer):
                continue
            else:
                msg = self._one(record)
                if msg is not None:
                    yield msg

    def _one(self, record: Any) -> BagMessage | None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Message):
            channel = self.channels.get(record.channel_id)
            if channel is None:
                self.problem = f"a message on channel {record.channel_id}, which no channel record declares"
                return None
            schema = self.schemas.get(channel.schema_id)
            return BagMessage(channel, schema, record.log_time, record.publish_time, record.sequence, record.data)
        return None


class MessageCheck:
    """Decodes the messages of a recording as wamrt messages of their schema's type: a decoder per type."""

    def __init__(self) -> None:
        self._decoders: dict[str, msgspec.json.Decoder[Any] | None] = {}

    def decode(self, m: BagMessage) -> WamrtMessage:
        """The wamrt message *m* holds; ``ValueError`` saying why it is not one."""
        if m.channel.message_encoding != MESSAGE_ENCODING:
            raise ValueError(f"message encoding {m.channel.message_encoding!r}, not {MESSAGE_ENCODING!r}")
        name = m.type_name
        if name not in self._decoders:
            cls = message_type(name)
            self._decoders[name] = msgspec.json.Decoder(cls) if cls is not None else None
        dec = self._decoders[name]
        if dec is None:
            raise ValueError(f"schema {name!r} is no wamrt message type")
        try:
            msg: WamrtMessage = dec.decode(m.data)
        except (msgspec.DecodeError, msgspec.ValidationError) as err:
            raise ValueError(f"not a valid {name}: {err}") from None
        return msg


# -- info -----------------------------------------------------------------------------------------------


@dataclass
class ChannelInfo:
    topic: str
    type: str
    messages: int = 0


@dataclass
class BagInfo:
    path: str
    complete: bool
    problem: str | None
    recording: bool  # a recorder has it open now
    size: int
    chunks: int
    messages: int
    start_ns: int | None
    end_ns: int | None
    channels: list[ChannelInfo] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    library: str = ""

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) / 1e9


def info(path: str | os.PathLike[str]) -> BagInfo:
    """What a recording holds, read from beginning to end (so a crashed one too)."""
    reader = BagReader(path)
    per_channel: dict[int, ChannelInfo] = {}
    start = end = None
    n = 0
    for m in reader.messages():
        ci = per_channel.get(m.channel.id)
        if ci is None:
            ci = per_channel[m.channel.id] = ChannelInfo(m.topic, m.type_name)
        ci.messages += 1
        n += 1
        start = m.log_time if start is None else min(start, m.log_time)
        end = m.log_time if end is None else max(end, m.log_time)
    for cid, ch in reader.channels.items():  # declared, with no message in a complete chunk
        if cid not in per_channel:
            schema = reader.schemas.get(ch.schema_id)
            per_channel[cid] = ChannelInfo(ch.topic, schema.name if schema else "")
    return BagInfo(
        path=str(reader.path),
        complete=reader.complete,
        problem=reader.problem,
        recording=reader.locked,
        size=reader.size,
        chunks=reader.chunks,
        messages=n,
        start_ns=start,
        end_ns=end,
        channels=sorted(per_channel.values(), key=lambda c: (c.topic, c.type)),
        metadata=reader.metadata,
        library=reader.header.library if reader.header else "",
    )


def recorded_rig(path: str | os.PathLike[str]) -> str | None:
    """The rig named in a recording's ``wamrt`` metadata (written before its first message), if any."""
    reader = BagReader(path)
    messages = reader.messages()
    try:
        next(messages, None)
    finally:
        messages.close()
    return reader.metadata.get(METADATA_NAME, {}).get("rig")


# -- playing ----------------------------------------------------------------------------------------------


def rewrite_rig(key: str, rig: str | None) -> str:
    """*key* with the rig part of ``wamrt/<rig>/...`` replaced by *rig* (None: as it is)."""
    if rig is None:
        return key
    parts = key.split("/", 2)
    if len(parts) >= 2 and parts[0] == "wamrt":
        parts[1] = rig
    return "/".join(parts)


@dataclass
class PlayResult:
    played: int = 0
    bad: int = 0
    skipped: int = 0  # not matched by the key filter
    passes: int = 0
    complete: bool = True
    problem: str | None = None


async def play(
    zcfg: zenoh.Config,
    path: str | os.PathLike[str],
    *,
    stop: Any,
    rate: float = 1.0,
    loop: bool = False,
    key_filter: list[str] | None = None,
    rig: str | None = None,
    say: Callable[[str], None] = lambda line: None,
) -> PlayResult:
    """Publish the messages of *path* on their keys (the rig part rewritten to *rig*) at their recorded
    spacing divided by *rate*, each decoded as its wamrt type first (a bad one is skipped: counted, said
    once); *key_filter*: only keys (after the rewrite) that one of these key expressions includes. With
    *loop*, again from the start until *stop* is set. A truncated file plays up to its last complete chunk,
    said once."""
    import asyncio

    import zenoh

    from wamrt.bus import Bus

    BagReader(path).check()  # a missing or non-MCAP file: said before connecting
    filters = [zenoh.KeyExpr(k) for k in key_filter or []]
    matches: dict[str, bool] = {}
    check = MessageCheck()
    result = PlayResult()
    aio = asyncio.get_running_loop()
    async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
        pubs: dict[tuple[str, type[WamrtMessage]], Publisher[Any]] = {}
        while not stop.is_set():
            reader = BagReader(path)
            t0: int | None = None
            anchor = aio.time()
            for m in reader.messages():
                if stop.is_set():
                    break
                key = rewrite_rig(m.topic, rig)
                if key not in matches:
                    matches[key] = not filters or any(f.includes(zenoh.KeyExpr(key)) for f in filters)
                if not matches[key]:
                    result.skipped += 1
                    continue
                try:
                    msg = check.decode(m)
                except ValueError as err:
                    if result.bad == 0:
                        say(f"skipped a message on {m.topic} at {m.log_time} ns: {err} (more are only counted)")
                    result.bad += 1
                    continue
                if t0 is None:
                    t0, anchor = m.log_time, aio.time()
                delay = anchor + (m.log_time - t0) / 1e9 / rate - aio.time()
                if delay > 0:
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(delay):
                            await stop.wait()
                    if stop.is_set():
                        break
                pub = pubs.get((key, type(msg)))
                if pub is None:
                    pub = pubs[key, type(msg)] = bus.publisher(
                        key, type(msg), congestion_control=zenoh.CongestionControl.BLOCK
                    )
                pub.put(msg)
                result.played += 1
            result.passes += 1
            if not reader.complete and result.complete:
                result.complete, result.problem = False, reader.problem
                say(f"{reader.path} is incomplete, played up to its last complete chunk: {reader.problem}")
            if not loop or result.played == 0:  # nothing to play: looping would spin
                break
    return result
