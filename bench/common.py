"""What the benchmarks share: their own loopback DDS domain, the load beside them, table rows as JSON.

Import it before rclpy: it keeps DDS on loopback and gives the process a ROS
domain of its own (a child process started with ``child_env()`` stays in it).
"""

from __future__ import annotations

import json
import os
import re
import resource
import statistics
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if os.environ.get("MTD_BENCH_CHILD") != "1":
    os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 101)

ROOT = Path(__file__).resolve().parent.parent
LOG_FORMAT = "[{severity}] [{time}] [{name}]: {message}"


def child_env(**extra: str) -> dict[str, str]:
    """The environment of a process a benchmark starts: same domain, timestamped ROS logs."""
    return {**os.environ, "MTD_BENCH_CHILD": "1", "RCUTILS_CONSOLE_OUTPUT_FORMAT": LOG_FORMAT,
            "PYTHONUNBUFFERED": "1", **extra}


def load() -> str:
    """The 1-minute load average and the core count: what ran beside a figure."""
    return f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def children_cpu() -> float:
    """CPU seconds (user + system) of every child process waited for so far, their children included."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))]


def median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


@dataclass
class Row:
    """One line of the table: our figure, the baseline's beside it, their ratio and the goal for it."""

    what: str
    ours: float
    baseline: float | None
    unit: str
    ratio: float | None
    goal: str
    met: bool | None
    load: str = field(default_factory=load)
    note: str = ""


def write_rows(path: str | None, rows: list[Row], details: dict[str, Any] | None = None) -> None:
    """Print the rows; with ``path``, also write them (and ``details``) as JSON for ``python -m bench``."""
    for row in rows:
        ratio = "" if row.ratio is None else f"  ratio {row.ratio:.2f} (goal {row.goal}: {'met' if row.met else 'MISSED'})"
        base = "" if row.baseline is None else f", baseline {row.baseline:.4g} {row.unit}"
        print(f"{row.what}: {row.ours:.4g} {row.unit}{base}{ratio}  [load {row.load}]"
              + (f"  {row.note}" if row.note else ""))
    if path:
        Path(path).write_text(json.dumps({"rows": [asdict(r) for r in rows], "details": details or {}}, indent=1)
                              + "\n")


def python() -> str:
    return sys.executable


SIM_LINE = re.compile(r"^\[simulator\] \[INFO\] \[(\d+\.\d+)\] \[[^\]]*\]: (.*)$")
EPISODE_LINE = re.compile(r"^episode (\d+) \((\w+), seed (\d+)\): (\w+), return [-\d.]+, (\d+) steps")


class SimulatorLog:
    """What a launch's output says of its simulator: when its peers connected and when it was done (its own
    clock), and every ended episode as (episode, task, seed, outcome, length)."""

    def __init__(self) -> None:
        self.stamps: dict[str, float] = {}
        self.episodes: list[tuple[int, str, int, str, int]] = []

    def feed(self, line: str) -> None:
        match = SIM_LINE.match(line)
        if not match:
            return
        stamp, message = float(match.group(1)), match.group(2)
        if message.startswith("peers connected"):
            self.stamps["start"] = stamp
        elif message.startswith("done:"):
            self.stamps["done"] = stamp
        elif episode := EPISODE_LINE.match(message):
            e, task, s, outcome, length = episode.groups()
            self.episodes.append((int(e), task, int(s), outcome, int(length)))

    @property
    def complete(self) -> bool:
        return set(self.stamps) == {"start", "done"}

    @property
    def seconds(self) -> float:
        return self.stamps["done"] - self.stamps["start"]
