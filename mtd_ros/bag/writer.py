"""Writing rosbag2-style MCAP: chunked files that a kill loses at most one chunk of, split by size or age, and
the folder's ``metadata.yaml``."""

from __future__ import annotations

import copy
import errno
import json
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable

from mcap.writer import CompressionType, Writer

from mtd_ros.bag.codec import (
    _MESSAGE_OVERHEAD,
    LIBRARY,
    MAX_CHUNK_SIZE,
    RELIABLE_QOS,
    SCHEMA_TEXT,
    STRING_TYPE,
    BagError,
    BagWriteError,
)

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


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
    """How a topic's messages are stored: the ROS default, or e.g. the Foxglove scene (protobuf)."""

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
