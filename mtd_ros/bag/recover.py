"""``mtd bag recover``: every complete chunk of a killed recording copied into a new, indexed file."""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from mtd_ros.bag.codec import RELIABLE_QOS, STRING_TYPE, BagError
from mtd_ros.bag.reader import _BoundedStream, _check_magic, chunk_records
from mtd_ros.bag.writer import McapFileWriter, TopicType, WriterOptions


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
