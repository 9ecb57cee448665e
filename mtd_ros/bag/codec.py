"""What every part of a bag shares: the CDR of ``std_msgs/String``, the rosbag2 constants, the reader's limits
and the errors."""

from __future__ import annotations

import struct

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

MAX_CHUNK_SIZE = 64 << 20
"""bytes of one chunk, compressed or not, that a reader accepts (the recorder's are ~1 MiB)"""
MAX_RECORD_SIZE = MAX_CHUNK_SIZE + (1 << 20)
"""bytes of one record (a chunk and its header, a summary section) that a reader reads at once"""


class BagError(ValueError):
    """A bag that cannot be read, written or recovered as asked; the text says why."""


class BagWriteError(BagError):
    """Writing failed (a full disk, a quota): the file was finished at its last complete chunk."""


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
