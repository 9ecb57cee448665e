"""MCAP bags the way rosbag2 writes them, read back, summarised and salvaged.

A bag is a rosbag2-style folder: ``<name>/<name>_0.mcap``, ``<name>_1.mcap``, ...
(one more file per split) and a ``metadata.yaml`` written when the bag is closed.
Every function that reads also takes a single ``.mcap`` file.

Each file uses the ``ros2`` profile, one ``ros2msg`` schema per message type and
``cdr`` channels, so ROS 2 bag tools read it. A topic may instead be declared with
another encoding (``BagWriter.add_topic``), e.g. the Foxglove scene: ``json``
messages with a ``jsonschema`` schema, which ROS tools list and skip. Messages go into chunks that are
closed (written and flushed to the OS) when they reach ``chunk_size`` bytes or
have been open ``max_chunk_duration`` seconds, so a killed writer loses at most
the open chunk. Such a file has no summary or footer; ``recover`` rewrites every
complete chunk of it into a new, finished file.

A full disk (or any failed write) loses only the chunk being written: the file is
cut back to its last complete chunk and finished there, its summary written into
room the writer reserved at the start (``WriterOptions.reserve``), so the bag is
valid and indexed; the write raises ``BagWriteError``.

Reading treats a bag as untrusted input: declared record, chunk and
decompressed sizes are checked against the file and ``MAX_CHUNK_SIZE`` before
anything is allocated, and chunks are decompressed by a bounded stream (a zstd
frame's header can claim gigabytes from a few kilobytes), so a crafted file
fails with a ``BagError`` in bounded memory.
"""

from __future__ import annotations

import copy
import errno
import heapq
import io
import json
import os
import struct
import time
import zlib
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator

import lz4.frame
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from mtd_ros.messages import EPISODE_EVENT, MessageError, decode
from mtd_ros.tasks import TASKS

STRING_TYPE = "std_msgs/msg/String"
SCHEMA_TEXT: dict[str, bytes] = {STRING_TYPE: b"string data\n"}
LIBRARY = "mtd_ros.bag"
RUN_METADATA = "mtd_run"
"""MCAP metadata record a recorder of an mtd-launch run writes: run_id, and the messages of other runs it left out"""
RELIABLE_QOS = (
    "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n"
    "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  liveliness: automatic\n"
    "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  avoid_ros_namespace_conventions: false\n"
)
"""rosbag2's YAML (metadata version 9) for the publishers' QoS: keep last 1000, reliable, volatile."""

_MESSAGE_OVERHEAD = 31
"""bytes of an MCAP Message record besides its data (opcode, length, header fields)"""

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}

MAX_CHUNK_SIZE = 64 << 20
"""bytes of one chunk, compressed or not, that a reader accepts (the recorder's are ~1 MiB)"""
MAX_RECORD_SIZE = MAX_CHUNK_SIZE + (1 << 20)
"""bytes of one record (a chunk and its header, a summary section) that a reader reads at once"""


class BagError(ValueError):
    """A bag that cannot be read, written or recovered as asked; the text says why."""


class BagWriteError(BagError):
    """Writing failed (a full disk, a quota): the file was finished at its last complete chunk."""


class _CommitFile:
    """The MCAP writer's output: bytes are staged in memory and handed to the OS on ``flush``.

    A chunk is therefore written whole or not at all: when the OS refuses part of it
    (ENOSPC, EDQUOT, EIO) the file is cut back to the end of the last write that
    succeeded, so what is on disk always ends at a record boundary.
    """

    def __init__(self, path: Path, opener: Callable[[Path], BinaryIO] | None = None) -> None:
        self.raw = opener(path) if opener else open(path, "wb", buffering=0)
        self.committed = 0
        self._staged = bytearray()

    def write(self, data: bytes) -> int:
        self._staged += data
        return len(data)

    def tell(self) -> int:
        return self.committed + len(self._staged)

    def flush(self) -> None:
        if not self._staged:
            return
        data = memoryview(bytes(self._staged))
        written = 0
        try:
            while written < len(data):
                n = self.raw.write(data[written:])
                if not n:
                    raise OSError(errno.EIO, "the file took no bytes")
                written += n
        except OSError:
            self.raw.truncate(self.committed)
            self.raw.seek(self.committed)
            self._staged.clear()
            raise
        self.committed += written
        self._staged.clear()

    def discard(self) -> None:
        self._staged.clear()

    def close(self) -> None:
        self.raw.close()


def cdr_string(text: str) -> bytes:
    """``std_msgs/msg/String`` serialised as CDR (little endian), as rmw_fastrtps does."""
    data = text.encode("utf-8")
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(data) + 1) + data + b"\x00"


def string_from_cdr(payload: bytes) -> str:
    """The ``data`` field of a CDR-serialised ``std_msgs/msg/String``."""
    if len(payload) < 8 or payload[1] not in (0, 1):
        raise BagError("not a CDR-encoded std_msgs/msg/String")
    fmt = "<I" if payload[1] == 1 else ">I"
    (size,) = struct.unpack_from(fmt, payload, 4)
    if size < 1 or 8 + size > len(payload):
        raise BagError("truncated CDR string")
    return payload[8 : 8 + size - 1].decode("utf-8")


@dataclass(frozen=True)
class WriterOptions:
    chunk_size: int = 1 << 20
    """close the open chunk once it holds this many bytes"""
    max_chunk_duration: float = 1.0
    """close the open chunk once it has been open this many seconds (wall clock)"""
    split_size: int = 0
    """start a new file once the current one reaches this many bytes (0: never)"""
    split_duration: float = 0.0
    """start a new file once it spans this many seconds of log time (0: never)"""
    compression: str = "zstd"
    """chunk compression: zstd, lz4 or none"""
    reserve: int = 1 << 20
    """bytes set aside on disk while a file is open (``<file>.reserve``), freed to finish the file
    (summary, index, footer: ~100 bytes a chunk) if the disk fills up; 0: none"""

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            raise BagError(f"compression must be one of {', '.join(_COMPRESSION)}, got {self.compression!r}")
        if self.chunk_size <= 0 or self.max_chunk_duration <= 0:
            raise BagError("chunk_size and max_chunk_duration must be positive")
        if self.chunk_size > MAX_CHUNK_SIZE // 2:
            raise BagError(f"chunk_size must be at most {MAX_CHUNK_SIZE // 2} bytes (readers accept "
                           f"{MAX_CHUNK_SIZE}-byte chunks)")
        if self.reserve < 0:
            raise BagError("reserve must be >= 0")
        if self.split_size < 0 or self.split_duration < 0:
            raise BagError("split_size and split_duration must be >= 0 (0 disables splitting)")


@dataclass(frozen=True)
class TopicType:
    """How a topic's messages are stored: the ROS default, or e.g. Foxglove JSON."""

    name: str = STRING_TYPE
    qos: str = RELIABLE_QOS
    message_encoding: str = "cdr"
    schema_encoding: str = "ros2msg"
    schema_text: bytes | None = None
    """None: the known text of ``name`` (``SCHEMA_TEXT``), else empty"""


@dataclass
class FileStats:
    path: Path
    message_count: int = 0
    start: int = 0
    end: int = 0
    topic_counts: Counter = field(default_factory=Counter)


class McapFileWriter:
    """One chunked MCAP file in the rosbag2 layout, flushed to the OS chunk by chunk."""

    def __init__(self, path: str | os.PathLike, options: WriterOptions = WriterOptions(),
                 clock: Callable[[], float] = time.monotonic,
                 opener: Callable[[Path], BinaryIO] | None = None) -> None:
        """``opener`` opens the file for writing (tests hand in one whose writes fail)."""
        self.path = Path(path)
        self.options = options
        self._clock = clock
        self._reserve = self.path.with_name(self.path.name + ".reserve")
        if options.reserve:
            with open(self._reserve, "wb") as f:
                f.write(bytes(options.reserve))  # really allocated (a sparse file would not help)
        self._file = _CommitFile(self.path, opener)
        self._writer = Writer(
            self._file,
            chunk_size=1 << 62,  # chunks are closed here, by size and by age
            compression=_COMPRESSION[options.compression],
        )
        self._writer.start(profile="ros2", library=LIBRARY)
        self.failure: str | None = None
        """why writing stopped, once it has"""
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: Counter = Counter()
        self._open_bytes = 0
        self._open_since: float | None = None
        self.stats = FileStats(self.path)
        self.closed = False
        self._saved = self._snapshot()
        self._guarded(self._file.flush)

    def _channel(self, topic: str, kind: TopicType) -> int:
        if topic not in self._channels:
            if kind.name not in self._schemas:
                text = SCHEMA_TEXT.get(kind.name, b"") if kind.schema_text is None else kind.schema_text
                self._schemas[kind.name] = self._writer.register_schema(kind.name, kind.schema_encoding, text)
            self._channels[topic] = self._writer.register_channel(
                topic, kind.message_encoding, self._schemas[kind.name], {"offered_qos_profiles": kind.qos}
            )
        return self._channels[topic]

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None,
              type_name: str = STRING_TYPE, qos: str = RELIABLE_QOS, schema_text: bytes | None = None,
              kind: TopicType | None = None) -> None:
        """Add one message; ``kind`` (if given) overrides ``type_name``, ``qos`` and ``schema_text``."""
        if self.failure is not None or self.closed:
            raise BagWriteError(f"{self.path}: writing stopped: {self.failure or 'the file is closed'}")
        channel = self._channel(topic, kind or TopicType(type_name, qos, schema_text=schema_text))
        self._sequence[channel] += 1
        self._writer.add_message(channel, int(log_time), bytes(data),
                                 int(log_time if publish_time is None else publish_time),
                                 self._sequence[channel])
        stats = self.stats
        stats.start = log_time if stats.message_count == 0 else min(stats.start, log_time)
        stats.end = max(stats.end, log_time)
        stats.message_count += 1
        stats.topic_counts[topic] += 1
        if self._open_since is None:
            self._open_since = self._clock()
        self._open_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._open_bytes >= self.options.chunk_size:
            self.flush()
        else:
            self.tick()

    def tick(self) -> None:
        """Close the open chunk if it has been open ``max_chunk_duration`` or longer."""
        if self._open_since is not None and self._clock() - self._open_since >= self.options.max_chunk_duration:
            self.flush()

    def flush(self) -> None:
        """Write the open chunk and its message index, and hand them to the OS."""
        self._guarded(self._writer.flush)
        self._saved = self._snapshot()
        self._open_bytes = 0
        self._open_since = None

    def _snapshot(self) -> tuple:
        """What the MCAP writer knows of the chunks on disk: restored if the next one fails.

        (The ``mcap`` writer keeps its chunk indexes and statistics privately; it has no
        API to take back a chunk that could not be written.)
        """
        w = self._writer
        return (len(w._Writer__chunk_indices), copy.deepcopy(w._Writer__statistics), copy.deepcopy(self.stats))

    def _guarded(self, action: Callable[[], None]) -> None:
        if self.failure is not None:
            raise BagWriteError(f"{self.path}: writing stopped: {self.failure}")
        try:
            action()
        except OSError as exc:
            self.failure = f"{exc.strerror or exc} (errno {exc.errno})"
            chunks, statistics, stats = self._saved
            del self._writer._Writer__chunk_indices[chunks:]
            self._writer._Writer__statistics = statistics
            self.stats.message_count, self.stats.start, self.stats.end = stats.message_count, stats.start, stats.end
            self.stats.topic_counts = stats.topic_counts
            self.close()
            raise BagWriteError(f"{self.path}: cannot write: {self.failure}; the file ends at its last complete "
                                f"chunk ({self.stats.message_count} messages) and is finished"
                                + ("" if self.closed_cleanly else " without its summary (run `mtd bag recover`)")
                                ) from None

    @property
    def size(self) -> int:
        return self._file.tell() + self._open_bytes

    closed_cleanly = True
    """False when even the summary could not be written after a failure"""

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Write the last chunk, ``metadata`` records, the summary (schemas, channels, statistics, indexes)
        and the footer.

        After a failed write only the summary and footer are written, into the room the
        reserve file gives back.
        """
        if self.closed:
            return
        if metadata and self.failure is None:
            self.flush()
            for name, data in metadata.items():
                self._writer.add_metadata(name, data)
        self.closed = True
        self._reserve.unlink(missing_ok=True)
        try:
            if self.failure is not None:
                self._file.discard()
                self._writer._Writer__chunk_builder.reset()  # the messages of the chunk that failed
            self._writer.finish()
            self._file.flush()
        except OSError as exc:
            self.closed_cleanly = False
            if self.failure is None:
                self.failure = f"{exc.strerror or exc} (errno {exc.errno})"
                raise BagWriteError(f"{self.path}: cannot finish the file: {self.failure}") from None
        finally:
            self._file.close()


class BagWriter:
    """A rosbag2-style bag folder; splits into ``<name>_<i>.mcap`` files by size or duration."""

    def __init__(self, folder: str | os.PathLike, options: WriterOptions = WriterOptions(),
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise BagError(f"bag folder {self.folder} exists and is not empty")
        self.folder.mkdir(parents=True, exist_ok=True)
        self.options = options
        self._clock = clock
        self._types: dict[str, TopicType] = {}
        self.files: list[FileStats] = []
        self._current: McapFileWriter | None = None
        self.closed = False

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    def add_topic(self, topic: str, type_name: str = STRING_TYPE, qos: str = RELIABLE_QOS,
                  kind: TopicType | None = None) -> None:
        """Declare a topic (listed in ``metadata.yaml`` even without messages); ``kind`` for non-ROS encodings."""
        self._types[topic] = kind or TopicType(type_name, qos)

    def _file_for(self, log_time: int) -> McapFileWriter:
        current = self._current
        if current is not None and current.stats.message_count:
            opts = self.options
            too_big = opts.split_size and current.size >= opts.split_size
            too_long = opts.split_duration and (log_time - current.stats.start) >= opts.split_duration * 1e9
            if too_big or too_long:
                current.close()
                current = None
        if current is None:
            path = self.folder / f"{self.folder.name}_{len(self.files)}.mcap"
            current = McapFileWriter(path, self.options, self._clock)
            self.files.append(current.stats)
            self._current = current
        return current

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        if self.closed:
            raise BagError("the bag is closed")
        self._file_for(log_time).write(topic, data, log_time, publish_time, kind=self._types.get(topic, TopicType()))

    def tick(self) -> None:
        if self._current is not None:
            self._current.tick()

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Finish the last file (with ``metadata``: MCAP metadata records, name -> string map) and metadata.yaml."""
        if self.closed:
            return
        if self._current is None:
            self._file_for(0)
        self._current.close(metadata)
        write_metadata(self.folder, self.files, self._types)
        self.closed = True

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_metadata(folder: Path, files: list[FileStats], types: dict[str, TopicType] | None = None) -> None:
    """rosbag2's ``metadata.yaml`` for a bag folder."""
    types = types or {}
    counts: Counter = Counter()
    for f in files:
        counts.update(f.topic_counts)
    topics = sorted(set(counts) | set(types))
    used = [f for f in files if f.message_count]
    start = min((f.start for f in used), default=0)
    end = max((f.end for f in used), default=0)
    lines = [
        "rosbag2_bagfile_information:",
        "  version: 9",
        "  storage_identifier: mcap",
        "  duration:",
        f"    nanoseconds: {end - start}",
        "  starting_time:",
        f"    nanoseconds_since_epoch: {start}",
        f"  message_count: {sum(counts.values())}",
        "  topics_with_message_count:",
    ]
    for topic in topics:
        kind = types.get(topic, TopicType())
        lines += [
            "    - topic_metadata:",
            f"        name: {topic}",
            f"        type: {kind.name}",
            f"        serialization_format: {kind.message_encoding}",
            f"        offered_qos_profiles: {json.dumps(kind.qos)}",
            '        type_description_hash: ""',
            f"      message_count: {counts[topic]}",
        ]
    lines += ['  compression_format: ""', '  compression_mode: ""', "  relative_file_paths:"]
    lines += [f"    - {f.path.name}" for f in files]
    lines.append("  files:")
    for f in files:
        lines += [
            f"    - path: {f.path.name}",
            "      starting_time:",
            f"        nanoseconds_since_epoch: {f.start}",
            "      duration:",
            f"        nanoseconds: {f.end - f.start}",
            f"      message_count: {f.message_count}",
        ]
    lines += ["  custom_data: ~", "  ros_distro: jazzy", ""]
    (folder / "metadata.yaml").write_text("\n".join(lines))


# ---- reading ---------------------------------------------------------------


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type_name: str
    log_time: int
    publish_time: int
    data: bytes
    encoding: str = "cdr"

    def text(self) -> str:
        """The JSON text of a ``std_msgs/msg/String`` message (or of a ``json``-encoded one)."""
        return self.data.decode("utf-8") if self.encoding == "json" else string_from_cdr(self.data)


def bag_files(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a bag (a folder or a single file), in recording order."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"no bag at {path} (give a bag folder, as mtd-record and mtd-launch write, or one .mcap file)")
    meta = path / "metadata.yaml"
    if meta.exists():
        names = _relative_file_paths(meta.read_text())
        if names:
            return [path / n for n in names]

    def index(p: Path) -> tuple[int, str]:
        tail = p.stem.rsplit("_", 1)[-1]
        return (int(tail) if tail.isdigit() else 0, p.name)

    files = sorted(path.glob("*.mcap"), key=index)
    if not files:
        raise BagError(f"{path} holds no .mcap file")
    return files


def _relative_file_paths(text: str) -> list[str]:
    names, inside = [], False
    for line in text.splitlines():
        if line.strip() == "relative_file_paths:":
            inside = True
        elif inside and line.strip().startswith("- "):
            names.append(line.strip()[2:].strip())
        elif inside:
            break
    return names


MAGIC = b"\x89MCAP0\r\n"


def _check_magic(path: Path, stream: BinaryIO) -> None:
    """Refuse a file that is empty or is no MCAP file at all (``recover`` cannot help those)."""
    head = stream.read(len(MAGIC))
    stream.seek(0)
    if not head:
        raise BagError(f"{path} is empty (0 bytes): no recording was written to it")
    if head != MAGIC[: len(head)]:  # a shorter prefix of it is a recording killed at once
        raise BagError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")


class _BoundedStream:
    """A bag file as the mcap reader sees it: no read past the end of the file, none over
    ``MAX_RECORD_SIZE`` at once, so that a declared length cannot make it allocate."""

    def __init__(self, raw: BinaryIO, path: Path) -> None:
        self._raw = raw
        self.path = path
        self.size = os.fstat(raw.fileno()).st_size

    def seekable(self) -> bool:
        return True

    def readable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def read(self, n: int | None = -1) -> bytes:
        left = max(0, self.size - self._raw.tell())
        n = left if n is None or n < 0 else min(n, left)
        if n > MAX_RECORD_SIZE:
            raise BagError(f"{self.path}: a record of {n} bytes, more than the {MAX_RECORD_SIZE} a reader accepts")
        return self._raw.read(n)


def _open_reader(path: Path, stream: BinaryIO):
    _check_magic(path, stream)
    try:
        reader = make_reader(stream)
        if reader.get_summary() is None:
            raise BagError(f"{path} has no summary: it was not closed (try `mtd bag recover {path}`)")
        return reader
    except (McapError, struct.error, EOFError, ValueError, KeyError, OverflowError, OSError) as exc:
        if isinstance(exc, BagError):
            raise
        raise BagError(f"{path} is not a complete MCAP file ({exc or type(exc).__name__}); "
                       f"try `mtd bag recover {path}`") from None


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    """``data`` decompressed, reading at most ``size + 1`` bytes out of it (never what a header claims)."""
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data))
        parts, got = [], 0
        while got <= size:
            part = reader.read(size + 1 - got)
            if not part:
                break
            parts.append(part)
            got += len(part)
        return b"".join(parts)
    if compression == "lz4":
        return lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    raise BagError(f"unknown chunk compression {compression!r}")


def chunk_records(chunk: Chunk, where: str = "bag") -> list:
    """The records of a chunk, decompressed within its declared size (at most ``MAX_CHUNK_SIZE``)."""
    if chunk.uncompressed_size > MAX_CHUNK_SIZE or len(chunk.data) > MAX_CHUNK_SIZE:
        raise BagError(f"{where}: a chunk of {chunk.uncompressed_size} bytes, more than the {MAX_CHUNK_SIZE} "
                       "a reader accepts")
    try:
        data = _decompress(chunk.data, chunk.compression, chunk.uncompressed_size)
    except (zstandard.ZstdError, RuntimeError, ValueError) as exc:  # lz4 raises RuntimeError
        if isinstance(exc, BagError):
            raise
        raise BagError(f"{where}: a chunk does not decompress ({exc})") from None
    if len(data) != chunk.uncompressed_size:
        raise BagError(f"{where}: a chunk decompresses to {'more' if len(data) > chunk.uncompressed_size else 'less'}"
                       f" than the {chunk.uncompressed_size} bytes it declares")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise BagError(f"{where}: a chunk fails its CRC")
    plain = Chunk(compression="", data=data, message_start_time=chunk.message_start_time,
                  message_end_time=chunk.message_end_time, uncompressed_crc=0, uncompressed_size=len(data))
    try:
        return breakup_chunk(plain, validate_crc=False)
    except (McapError, struct.error, EOFError, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f"{where}: a chunk holds a broken record ({exc})") from None


def _read_chunk(stream: _BoundedStream, index) -> Chunk:
    """The chunk record an index entry points at, after checking the entry against the file."""
    start, length = index.chunk_start_offset, index.chunk_length
    if not 0 < start < stream.size or length < 9 or start + length > stream.size or length > MAX_RECORD_SIZE:
        raise BagError(f"{stream.path}: a chunk index points outside the file (offset {start}, length {length})")
    stream.seek(start)
    head = stream.read(9)
    opcode, size = struct.unpack("<BQ", head)
    if opcode != Opcode.CHUNK or size != length - 9:
        raise BagError(f"{stream.path}: no chunk record where the index says (offset {start})")
    try:
        return Chunk.read(ReadDataStream(io.BytesIO(stream.read(size))))
    except (McapError, struct.error, EOFError, ValueError, UnicodeDecodeError) as exc:
        raise BagError(f"{stream.path}: a broken chunk record at offset {start} ({exc})") from None


def _file_messages(file: Path, wanted: list[str] | None) -> Iterator[BagMessage]:
    """One file's messages in log-time order, a chunk at a time (chunks loaded as their start time comes)."""
    with open(file, "rb") as raw:
        stream = _BoundedStream(raw, file)
        summary = _open_reader(file, stream).get_summary()
        channels = {cid: c for cid, c in summary.channels.items() if wanted is None or c.topic in wanted}
        indexes = sorted(summary.chunk_indexes, key=lambda ci: (ci.message_start_time, ci.chunk_start_offset))
        heap: list[tuple[int, int, Message]] = []
        order = 0
        i = 0
        while i < len(indexes) or heap:
            while i < len(indexes) and (not heap or indexes[i].message_start_time <= heap[0][0]):
                for record in chunk_records(_read_chunk(stream, indexes[i]), str(file)):
                    if isinstance(record, Message) and record.channel_id in channels:
                        heapq.heappush(heap, (record.log_time, order, record))
                        order += 1
                i += 1
            if heap:
                _, _, message = heapq.heappop(heap)
                channel = channels[message.channel_id]
                schema = summary.schemas.get(channel.schema_id)
                yield BagMessage(channel.topic, schema.name if schema else "", message.log_time,
                                 message.publish_time, message.data, channel.message_encoding)


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Every message of a bag in log-time order (files in order), optionally only of ``topics``.

    The bag is read as untrusted: sizes are checked before they are allocated, chunks
    decompress within their declared size; anything wrong is a ``BagError``.
    """
    wanted = None if topics is None else list(topics)
    for file in bag_files(path):
        yield from _file_messages(file, wanted)


def episode_events(path: str | os.PathLike) -> list[dict]:
    """The valid episode start/end events of a bag, in order (topics named ``.../episode``)."""
    topics = [t for t in topic_names(path) if t.rsplit("/", 1)[-1] == "episode"]
    events: list[dict] = []
    if not topics:
        return events
    for msg in read_messages(path, topics):
        try:
            events.append(decode(msg.text(), EPISODE_EVENT))
        except (MessageError, BagError):
            continue
    return events


def metadata(path: str | os.PathLike, name: str) -> dict[str, str]:
    """The MCAP metadata records called ``name`` in every file of a bag, merged."""
    out: dict[str, str] = {}
    for file in bag_files(path):
        with open(file, "rb") as raw:
            for record in _open_reader(file, _BoundedStream(raw, file)).iter_metadata():
                if record.name == name:
                    out.update(record.metadata)
    return out


def topic_names(path: str | os.PathLike, encoding: str | None = None) -> list[str]:
    """The bag's topics; with ``encoding`` (e.g. ``cdr``: the ROS topics) only those stored so."""
    names: set[str] = set()
    for file in bag_files(path):
        with open(file, "rb") as raw:
            summary = _open_reader(file, _BoundedStream(raw, file)).get_summary()
            names.update(c.topic for c in summary.channels.values()
                         if encoding is None or c.message_encoding == encoding)
    return sorted(names)


@dataclass
class TopicInfo:
    name: str
    type_name: str
    count: int
    serialization: str = "cdr"


@dataclass
class BagInfo:
    path: Path
    files: list[Path]
    size: int
    start: int
    end: int
    message_count: int
    chunk_count: int
    compression: str
    topics: list[TopicInfo]
    episodes: dict[str, Counter]
    """task -> outcome -> number of ended episodes"""

    @property
    def duration(self) -> float:
        return (self.end - self.start) / 1e9


def info(path: str | os.PathLike) -> BagInfo:
    """What ``ros2 bag info`` shows, plus the episodes per task and outcome."""
    files = bag_files(path)
    topics: dict[str, TopicInfo] = {}
    start, end, count, chunks, compressions = None, 0, 0, 0, set()
    for file in files:
        with open(file, "rb") as raw:
            summary = _open_reader(file, _BoundedStream(raw, file)).get_summary()
        stats = summary.statistics
        if stats and stats.message_count:
            start = stats.message_start_time if start is None else min(start, stats.message_start_time)
            end = max(end, stats.message_end_time)
            count += stats.message_count
            chunks += stats.chunk_count
        compressions.update(ci.compression or "none" for ci in summary.chunk_indexes)
        for cid, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            entry = topics.setdefault(channel.topic, TopicInfo(channel.topic, schema.name if schema else "", 0,
                                                               channel.message_encoding))
            entry.count += stats.channel_message_counts.get(cid, 0) if stats else 0
    episodes: dict[str, Counter] = defaultdict(Counter)
    for event in episode_events(path):
        if event["event"] == "end":
            episodes[event["task"]][event["outcome"]] += 1
    return BagInfo(Path(path), files, sum(f.stat().st_size for f in files), start or 0, end, count, chunks,
                   ", ".join(sorted(compressions)) or "none", sorted(topics.values(), key=lambda t: t.name),
                   dict(episodes))


def format_info(bag: BagInfo) -> str:
    def stamp(ns: int) -> str:
        sec, frac = divmod(ns, 10**9)
        return time.strftime("%b %d %Y %H:%M:%S", time.localtime(sec)) + f".{frac:09d} ({sec}.{frac:09d})"

    lines = [
        f"Files:             {', '.join(f.name for f in bag.files)}",
        f"Bag size:          {_human(bag.size)}",
        "Storage id:        mcap",
        f"Duration:          {bag.duration:.3f}s",
        f"Start:             {stamp(bag.start)}",
        f"End:               {stamp(bag.end)}",
        f"Messages:          {bag.message_count}",
        f"Chunks:            {bag.chunk_count} ({bag.compression})",
    ]
    for i, t in enumerate(bag.topics):
        head = "Topic information: " if i == 0 else " " * 19
        lines.append(f"{head}Topic: {t.name} | Type: {t.type_name} | Count: {t.count} | "
                     f"Serialization Format: {t.serialization}")
    if not bag.topics:
        lines.append("Topic information:")
    total = sum(sum(c.values()) for c in bag.episodes.values())
    lines.append(f"Episodes:          {total}")
    for task in sorted(bag.episodes, key=lambda t: (TASKS.index(t) if t in TASKS else len(TASKS), t)):
        outcomes = ", ".join(f"{o}: {n}" for o, n in sorted(bag.episodes[task].items()))
        lines.append(f"                   {task:<9}{sum(bag.episodes[task].values()):>4}  ({outcomes})")
    return "\n".join(lines)


def _human(size: int) -> str:
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{size} B"
        value /= 1024
    return f"{size} B"


# ---- recovery --------------------------------------------------------------


@dataclass
class RecoverReport:
    source: Path
    output: Path
    messages: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    complete: bool = False
    """the source had its footer: nothing was lost"""
    stopped_at: str = ""
    """why reading the source stopped before a footer, if it did"""


def recover(source: str | os.PathLike, output: str | os.PathLike,
            options: WriterOptions = WriterOptions()) -> RecoverReport:
    """Copy every message of every complete chunk of ``source`` into a new, indexed ``output`` file.

    Reads ``source`` as a stream (it may lack its summary and footer, or end in the
    middle of a record) and stops at the first incomplete record; a chunk whose
    data does not decompress or fails its CRC is skipped and counted.
    """
    source, output = Path(source), Path(output)
    if source.resolve() == output.resolve():
        raise BagError("recover writes a new file; give an output path other than the source")
    if not source.is_file():
        raise BagError(f"no file at {source}")
    with open(source, "rb") as stream:
        _check_magic(source, stream)
    report = RecoverReport(source, output)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    writer = McapFileWriter(output, options, clock=lambda: 0.0)

    def take(record: object) -> None:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            schema = schemas.get(channel.schema_id)
            kind = TopicType(schema.name if schema else STRING_TYPE,
                             channel.metadata.get("offered_qos_profiles", RELIABLE_QOS), channel.message_encoding,
                             schema.encoding if schema else "ros2msg", schema.data if schema else None)
            writer.write(channel.topic, record.data, record.log_time, record.publish_time, kind=kind)
            report.messages += 1

    with open(source, "rb") as raw:
        try:
            for record in StreamReader(_BoundedStream(raw, source), emit_chunks=True).records:
                if isinstance(record, Chunk):
                    try:
                        inner = chunk_records(record, str(source))
                    except BagError:  # a damaged chunk: it does not decompress, or fails its CRC
                        report.bad_chunks += 1
                        continue
                    report.chunks += 1
                    for r in inner:
                        take(r)
                elif isinstance(record, Footer):
                    report.complete = True
                else:
                    take(record)
        except (McapError, struct.error, EOFError, ValueError, OverflowError) as exc:
            report.stopped_at = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    writer.close()
    return report
