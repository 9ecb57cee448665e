"""The ``mtd`` command line: evaluate policies, inspect bags, train and plot."""

from __future__ import annotations

import argparse
import sys
from importlib import import_module
from importlib.metadata import entry_points
from typing import Callable

from mtd_ros.cli.common import HelpFormatter, OneLineParser, plain, run_command

SUBCOMMANDS = ("mtd_ros.cli.evaluate", "mtd_ros.cli.bag", "mtd_ros.cli.data", "mtd_ros.cli.experts",
               "mtd_ros.cli.gpt", "mtd_ros.cli.plot", "mtd_ros.cli.case", "mtd_ros.cli.twin")
"""The modules whose ``add_parser(sub)`` adds subcommands."""

PLUGIN_GROUP = "mtd_ros.commands"
"""Entry points (``name = "module:add_parser"``) that add subcommands from elsewhere: ``mtd swap`` from the nodes
(a ROS client), ``mtd research`` from ``mtd_ros.research``, and any other installed package's."""


def _subcommand_hooks() -> list[Callable[[argparse._SubParsersAction], None]]:
    hooks = [import_module(module).add_parser for module in SUBCOMMANDS]
    return hooks + [ep.load() for ep in sorted(entry_points(group=PLUGIN_GROUP), key=lambda ep: ep.name)]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="mtd", description=plain(__doc__), formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for hook in _subcommand_hooks():
        hook(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Usage and input errors exit 2 with one line saying what to fix, as argparse's own do."""
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
