"""MCAP bags the way rosbag2 writes them, read back, summarised and salvaged.

A bag is a rosbag2-style folder: ``<name>/<name>_0.mcap``, ``<name>_1.mcap``, ...
(one more file per split) and a ``metadata.yaml`` written when the bag is closed.
Every function that reads also takes a single ``.mcap`` file.

Each file uses the ``ros2`` profile, one ``ros2msg`` schema per message type and
``cdr`` channels, so ROS 2 bag tools read it. A topic may instead be declared with
another encoding (``BagWriter.add_topic``), e.g. the Foxglove scene: ``protobuf``
messages with foxglove-sdk's ``protobuf`` schema, which ROS tools list and skip. Messages go into chunks that are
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

Modules: ``codec`` (CDR, constants, errors), ``writer``, ``reader``, ``info``, ``recover``; ``recorded`` (a bag's
episodes as objects) and ``replay`` (a bag's messages on their recorded timeline) build on them.

May import: core, wire, sim, twin.
"""

from mtd_ros.bag.codec import (
    LIBRARY,
    MAX_CHUNK_SIZE,
    MAX_RECORD_SIZE,
    RELIABLE_QOS,
    RUN_METADATA,
    SCHEMA_TEXT,
    STRING_TYPE,
    BagError,
    BagWriteError,
    cdr_string,
    string_from_cdr,
)
from mtd_ros.bag.info import BagInfo, TopicInfo, format_info, info
from mtd_ros.bag.reader import (
    MAGIC,
    BagMessage,
    bag_files,
    chunk_records,
    episode_events,
    metadata,
    read_messages,
    topic_names,
)
from mtd_ros.bag.recover import RecoverReport, recover
from mtd_ros.bag.writer import BagWriter, FileStats, McapFileWriter, TopicType, WriterOptions, write_metadata

__all__ = [
    "BagError", "BagInfo", "BagMessage", "BagWriteError", "BagWriter", "FileStats", "LIBRARY", "MAGIC",
    "MAX_CHUNK_SIZE", "MAX_RECORD_SIZE", "McapFileWriter", "RELIABLE_QOS", "RUN_METADATA", "RecoverReport",
    "SCHEMA_TEXT", "STRING_TYPE", "TopicInfo", "TopicType", "WriterOptions", "bag_files", "cdr_string",
    "chunk_records", "episode_events", "format_info", "info", "metadata", "read_messages", "recover",
    "string_from_cdr", "topic_names", "write_metadata",
]
