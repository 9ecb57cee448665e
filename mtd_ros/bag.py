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
"""

from __future__ import annotations

import json
import os
import struct
import time
import zlib
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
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


class BagError(ValueError):
    """A bag that cannot be read, written or recovered as asked; the text says why."""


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

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            raise BagError(f"compression must be one of {', '.join(_COMPRESSION)}, got {self.compression!r}")
        if self.chunk_size <= 0 or self.max_chunk_duration <= 0:
            raise BagError("chunk_size and max_chunk_duration must be positive")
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
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.options = options
        self._clock = clock
        self._file: BinaryIO = open(self.path, "wb")
        self._writer = Writer(
            self._file,
            chunk_size=1 << 62,  # chunks are closed here, by size and by age
            compression=_COMPRESSION[options.compression],
        )
        self._writer.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: Counter = Counter()
        self._open_bytes = 0
        self._open_since: float | None = None
        self.stats = FileStats(self.path)
        self.closed = False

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
        self._writer.flush()
        self._open_bytes = 0
        self._open_since = None

    @property
    def size(self) -> int:
        return self._file.tell() + self._open_bytes

    def close(self, metadata: dict[str, dict[str, str]] | None = None) -> None:
        """Write the last chunk, ``metadata`` records, the summary (schemas, channels, statistics, indexes)
        and the footer."""
        if self.closed:
            return
        if metadata:
            self.flush()
        for name, data in (metadata or {}).items():
            self._writer.add_metadata(name, data)
        self._writer.finish()
        self._file.close()
        self.closed = True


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


def _open_reader(path: Path, stream: BinaryIO):
    _check_magic(path, stream)
    try:
        reader = make_reader(stream)
        if reader.get_summary() is None:
            raise BagError(f"{path} has no summary: it was not closed (try `mtd bag recover {path}`)")
        return reader
    except (McapError, struct.error, EOFError) as exc:
        raise BagError(f"{path} is not a complete MCAP file ({exc or type(exc).__name__}); "
                       f"try `mtd bag recover {path}`") from None


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Every message of a bag in log-time order (files in order), optionally only of ``topics``."""
    wanted = None if topics is None else list(topics)
    for file in bag_files(path):
        with open(file, "rb") as stream:
            reader = _open_reader(file, stream)
            try:
                for schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                    yield BagMessage(channel.topic, schema.name if schema else "", message.log_time,
                                     message.publish_time, message.data, channel.message_encoding)
            except (McapError, struct.error, EOFError, zlib.error) as exc:
                raise BagError(f"{file}: {exc}; try `mtd bag recover {file}`") from None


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
        with open(file, "rb") as stream:
            for record in _open_reader(file, stream).iter_metadata():
                if record.name == name:
                    out.update(record.metadata)
    return out


def topic_names(path: str | os.PathLike, encoding: str | None = None) -> list[str]:
    """The bag's topics; with ``encoding`` (e.g. ``cdr``: the ROS topics) only those stored so."""
    names: set[str] = set()
    for file in bag_files(path):
        with open(file, "rb") as stream:
            summary = _open_reader(file, stream).get_summary()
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
        with open(file, "rb") as stream:
            summary = _open_reader(file, stream).get_summary()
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

    with open(source, "rb") as stream:
        try:
            for record in StreamReader(stream, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception:  # a damaged chunk: zstd/lz4/CRC errors have no common base
                        report.bad_chunks += 1
                        continue
                    report.chunks += 1
                    for r in inner:
                        take(r)
                elif isinstance(record, Footer):
                    report.complete = True
                else:
                    take(record)
        except (McapError, struct.error, EOFError, ValueError) as exc:
            report.stopped_at = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    writer.close()
    return report
