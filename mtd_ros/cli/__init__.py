"""The ``mtd`` command line: one entry (``main``), one module per subcommand group, one error handler.

May import: every layer; nothing in the library imports it.
"""

from mtd_ros.cli.common import (
                                HelpFormatter,
                                OneLineParser,
                                plain,
                                policy_names,
                                run_command,
                                scenario_from_args,
                                write_json,
)
from mtd_ros.cli.main import build_parser, main

__all__ = ["HelpFormatter", "OneLineParser", "build_parser", "main", "plain", "policy_names", "run_command",
           "scenario_from_args", "write_json"]
