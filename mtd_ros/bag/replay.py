"""When a replayed bag's messages go out, and on which topic: the schedule behind ``mtd-play``.

A pass plays the selected messages at their recorded spacing divided by the rate,
the first one at the pass's start. The next pass (``loops`` > 1, or None for
ever) starts where the last one ended: its first message goes out right after
the previous pass's last one, as ``ros2 bag play --loop`` does, so the offsets
keep growing. A pass without messages ends the schedule.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Collection, Iterable, Iterator, Mapping

from mtd_ros.bag import BagMessage


@dataclass(frozen=True)
class Scheduled:
    offset: float
    """seconds after the start of playback"""
    topic: str
    """the topic to publish on (after remapping)"""
    message: BagMessage
    loop: int
    """0 for the first pass"""


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """``FROM:=TO`` rules as a mapping; ValueError for a malformed one."""
    remaps = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ValueError(f"a remap is FROM:=TO, got {item!r}")
        remaps[src] = dst
    return remaps


def schedule(read: Callable[[], Iterable[BagMessage]], rate: float = 1.0, loops: int | None = 1,
             topics: Collection[str] | None = None, remaps: Mapping[str, str] | None = None) -> Iterator[Scheduled]:
    """Every message of ``loops`` passes over ``read()`` (called once per pass, in log-time order).

    ``topics``: play only these (None: all); ``remaps``: publish topic FROM on TO.
    """
    if rate <= 0:
        raise ValueError(f"rate must be positive, got {rate}")
    if loops is not None and loops < 0:
        raise ValueError(f"loops must be >= 0 or None (for ever), got {loops}")
    remaps = remaps or {}
    base, loop = 0.0, 0
    while loops is None or loop < loops:
        first, offset = None, base
        for msg in read():
            if topics is not None and msg.topic not in topics:
                continue
            first = msg.log_time if first is None else first
            offset = base + (msg.log_time - first) / 1e9 / rate
            yield Scheduled(offset, remaps.get(msg.topic, msg.topic), msg, loop)
        if first is None:
            return
        base, loop = offset, loop + 1
