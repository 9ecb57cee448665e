"""What every ``mtd`` subcommand shares: help formatting, one-line usage errors, the one error handler."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from mtd_ros.core.params import UsageError, parse_assignments

if TYPE_CHECKING:
    from mtd_ros.core.scenario import ScenarioConfig


def plain(doc: str | None) -> str:
    """A docstring as ``--help`` shows it: reST ``literals`` without their backticks."""
    return re.sub(r"``([^`]+)``", r"\1", doc or "").strip()


def policy_names(deployable: bool = False) -> str:
    """The registry's policy names; ``deployable`` leaves out those that read the simulator (the oracle)."""
    from mtd_ros.policies import known_policies, needs_simulator

    return ", ".join(n for n in known_policies() if not (deployable and needs_simulator(n)))


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults after each option's help, descriptions as written, and ``%(policies)s`` (``%(deployable)s``:
    those a node can host) replaced by the registered policy names, read only when help is shown (the
    registry imports torch)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.default == []:  # nothing worth showing
            return action.help
        return super()._get_help_string(action)

    def _expand_help(self, action: argparse.Action) -> str:
        for key, deployable in (("%(policies)s", False), ("%(deployable)s", True)):
            if action.help and key in action.help:
                action.help = action.help.replace(key, policy_names(deployable))
        return super()._expand_help(action)


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line saying what to fix (exit 2), not the usage block and then the error."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def scenario_from_args(overrides: list[str] | None) -> "ScenarioConfig":
    """``--scenario key=value ...`` on top of the defaults; ``UsageError`` names the field and its type."""
    from mtd_ros.core.scenario import ScenarioConfig

    changes = parse_assignments(overrides, "--scenario")
    try:
        return ScenarioConfig().replace(**changes)
    except ValueError as exc:
        raise UsageError(f"--scenario: {exc}") from None


def write_json(path: str, doc: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path}")


USER_ERRORS: tuple[type[Exception], ...] = (ValueError, OSError)
"""What a user can fix (a bad spec, parameter, file or path): ``UsageError``, ``PolicyError``, ``BagError``,
``DatasetError``, ``RenderError`` are all ``ValueError``s. ``MTD_DEBUG=1`` shows the traceback instead."""


def command_name(args: argparse.Namespace) -> str:
    """``mtd dataset build`` from the parsed arguments: a group's subcommand is in ``<group>_command``."""
    group = getattr(args, "command", None)
    return " ".join(filter(None, ("mtd", group, getattr(args, f"{group}_command", None))))


def run_command(args: argparse.Namespace) -> int:
    """Run the parsed subcommand; a user's error is one line on stderr saying what to fix, exit 2."""
    try:
        return args.func(args)
    except USER_ERRORS as exc:
        if os.environ.get("MTD_DEBUG"):
            raise
        print(f"{command_name(args)}: {exc}", file=sys.stderr)
        return 2
