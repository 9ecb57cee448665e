"""``mtd bag info`` and ``mtd bag recover``: look into a bag, salvage a killed one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mtd_ros import bag


def cmd_info(args: argparse.Namespace) -> int:
    try:
        print(bag.format_info(bag.info(args.bag)))
    except bag.BagError as exc:
        print(f"mtd bag info: {exc}", file=sys.stderr)
        return 2
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    source = Path(args.source)
    output = Path(args.output) if args.output else source.with_name(source.stem + "_recovered.mcap")
    if output.exists() and not args.force:
        print(f"mtd bag recover: {output} exists (use --force to overwrite)", file=sys.stderr)
        return 2
    try:
        report = bag.recover(source, output)
    except (bag.BagError, OSError) as exc:
        print(f"mtd bag recover: {exc}", file=sys.stderr)
        return 2
    if report.complete:
        state = "complete source, nothing lost"
    else:
        state = f"source ends early ({report.stopped_at or 'no footer'})"
    print(f"recovered {report.messages} messages from {report.chunks} complete chunks of {source} "
          f"into {output}; {state}" + (f"; skipped {report.bad_chunks} damaged chunks" if report.bad_chunks else ""))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add ``bag info`` and ``bag recover`` to the ``mtd`` command line."""
    from mtd_ros.cli import HelpFormatter

    parser = subparsers.add_parser("bag", help="inspect or recover MCAP bags", formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="bag_command", required=True)
    info = sub.add_parser("info", help="topics, counts, duration, size and episodes of a bag (like ros2 bag info)",
                          formatter_class=HelpFormatter)
    info.add_argument("bag", help="a bag folder or one .mcap file")
    info.set_defaults(func=cmd_info)
    recover = sub.add_parser("recover", help="salvage every complete chunk of a killed recording into a valid bag",
                             formatter_class=HelpFormatter)
    recover.add_argument("source", help="the broken .mcap file")
    recover.add_argument("-o", "--output", help="the new .mcap file (default: <source>_recovered.mcap)")
    recover.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    recover.set_defaults(func=cmd_recover)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mtd")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)
