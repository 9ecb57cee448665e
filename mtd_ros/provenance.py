"""Where a trained artefact came from: code commit, date, versions, command line."""

from __future__ import annotations

import subprocess
import sys
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any


def git_commit() -> str | None:
    """HEAD of the checkout this package runs from, ``-dirty`` if ``mtd_ros/`` has uncommitted changes."""
    try:
        root = Path(__file__).resolve().parents[1]
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "mtd_ros"], cwd=root, capture_output=True,
                               text=True, timeout=10)
        if commit.returncode:
            return None
        return commit.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(command: str | None = None) -> dict[str, Any]:
    import torch

    try:
        package = version("mtd-ros")
    except PackageNotFoundError:
        package = None
    return {"git_commit": git_commit(), "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "package_version": package, "torch_version": torch.__version__, "python": sys.version.split()[0],
            "command": command if command is not None else " ".join(sys.argv)}
