"""Reading a bag as untrusted input: every declared size checked before anything is allocated, chunks
decompressed through a bounded stream."""

from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterable, Iterator

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from mtd_ros.bag.codec import MAX_CHUNK_SIZE, MAX_RECORD_SIZE, BagError, string_from_cdr
from mtd_ros.wire.messages import EPISODE_EVENT, MessageError, decode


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
