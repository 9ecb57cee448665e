"""Warnings about dropped input, throttled: a flood of junk must not become a flood of log.

At most one line per reason (``kind``) per ``period`` seconds. A line stands for every drop of its kind since the
line before, and says how many where that is more than one, so the lines still count every drop exactly; ``flush``
writes what is pending (at shutdown).
"""

from __future__ import annotations

import re
import time
from collections import Counter
from typing import Callable, Iterable

_COUNT = re.compile(r" \[(\d+) \S+ since the last line\]$")


class ThrottledLog:
    def __init__(self, write: Callable[[str], None], period: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.write, self.period, self.clock = write, period, clock
        self.counts: Counter = Counter()
        """every drop, per kind"""
        self._pending: Counter = Counter()
        self._last_text: dict[str, str] = {}
        self._last_line: dict[str, float] = {}

    def __call__(self, kind: str, text: str) -> None:
        self.counts[kind] += 1
        self._pending[kind] += 1
        self._last_text[kind] = text
        now = self.clock()
        if now - self._last_line.get(kind, -float("inf")) >= self.period:
            self._last_line[kind] = now
            self._line(kind)

    def flush(self) -> None:
        for kind in sorted(k for k, n in self._pending.items() if n):
            self._line(kind)

    def _line(self, kind: str) -> None:
        n, self._pending[kind] = self._pending[kind], 0
        self.write(self._last_text[kind] + (f" [{n} {kind} since the last line]" if n > 1 else ""))


def counted(lines: Iterable[str]) -> int:
    """How many drops the lines ``ThrottledLog`` wrote stand for."""
    return sum(int(m.group(1)) if (m := _COUNT.search(line.rstrip())) else 1 for line in lines)
