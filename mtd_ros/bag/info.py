"""``mtd bag info``: topics, counts, duration, size and episodes of a bag, like ``ros2 bag info``."""

from __future__ import annotations

import os
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

from mtd_ros.bag.reader import _BoundedStream, _open_reader, bag_files, episode_events
from mtd_ros.core.tasks import TASKS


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
