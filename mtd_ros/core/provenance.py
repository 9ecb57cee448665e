"""Where a run, a bag or a checkpoint came from: code commit, scenario code hash, versions.

Shared by every trainer and by the simulator's self-describing episode events,
so that an artefact can always be tied to the code and scenario that made it.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
import sys
from datetime import datetime, timezone
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

PACKAGES = ("mtd-ros", "torch", "stable-baselines3", "highway-env", "gymnasium")


@lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The checkout's HEAD (``-dirty`` if ``mtd_ros/`` has changes), or None outside a git checkout."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        if commit.returncode:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "mtd_ros"], cwd=root, capture_output=True,
                               text=True, timeout=10)
        return commit.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


@lru_cache(maxsize=1)
def env_hash() -> str:
    """Hash of the scenario code (``sim/env.py``, then ``core/scenario.py``): ties a run to its exact scenario.

    Read from the package's files, so that asking costs no highway-env import.
    """
    package = Path(__file__).resolve().parents[1]
    files = (package / "sim" / "env.py", package / "core" / "scenario.py")
    return hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()[:16]


@lru_cache(maxsize=1)
def package_version() -> str:
    try:
        return version("mtd-ros")
    except PackageNotFoundError:
        return "unknown"


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    return out


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def code_identity() -> dict[str, Any]:
    """What every self-describing record carries: package version, git commit, env code hash."""
    return {"package_version": package_version(), "git_commit": git_commit(), "env_py_sha256": env_hash()}


def checkpoint_hashes(policy: Any) -> dict[str, str]:
    """sha256 of every file a policy loaded (a policy lists them in an optional ``checkpoints`` attribute)."""
    return {str(Path(f).resolve()): file_sha256(f) for f in getattr(policy, "checkpoints", ()) or ()}


def provenance(command: str | None = None) -> dict[str, Any]:
    """What a trained artefact records of its making: commit, date, versions, command line."""
    import torch

    return {"git_commit": git_commit(), "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "package_version": package_version(), "torch_version": torch.__version__,
            "python": sys.version.split()[0], "env_py_sha256": env_hash(),
            "command": command if command is not None else " ".join(sys.argv)}
