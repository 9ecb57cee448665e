"""How fast does ``mtd dataset build`` turn bags into a dataset, against a bare mcap read of the same bags?

    .venv/bin/python bench/dataset_build.py BAG [BAG ...] --repeats 3

Baseline: the ``mcap`` package's reader iterating every message of every file
(decompression included, no decoding). Ours: ``mtd_ros.data.build`` (read, decode
and validate every document, check every episode, pack, compute the manifest)
plus ``Dataset.save``. The two alternate, ``--repeats`` times each, so both see
the same machine load; prints the best time of each, messages/s and the ratio.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from mtd_ros.bag import bag_files
from mtd_ros.data.build import BuildOptions, build


def bare_read(bags: list[Path]) -> int:
    count = 0
    for bag in bags:
        for file in bag_files(bag):
            with open(file, "rb") as f:
                for _ in make_reader(f).iter_messages():
                    count += 1
    return count


def ours(bags: list[Path]) -> int:
    data = build(bags, BuildOptions(mix="all", command="bench"), progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        data.save(Path(tmp) / "ds")
    return data.steps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("bags", nargs="+", type=Path, help="bag folders")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    best = {"bare mcap read": float("inf"), "mtd dataset build": float("inf")}
    messages = steps = 0
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        messages = bare_read(args.bags)
        best["bare mcap read"] = min(best["bare mcap read"], time.perf_counter() - t0)
        t0 = time.perf_counter()
        steps = ours(args.bags)
        best["mtd dataset build"] = min(best["mtd dataset build"], time.perf_counter() - t0)
    base = best["bare mcap read"]
    print(f"{messages} messages, {steps} dataset steps, best of {args.repeats}")
    for name, seconds in best.items():
        print(f"{name:<18} {seconds:7.2f} s  {messages / seconds:9.0f} msg/s  {seconds / base:6.1f}x the bare read's time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
