"""A real wheel, installed outside the source tree, runs `mtd evaluate` and `mtd-launch drive`.

The editable install of the test venv finds every module in the source tree, so
it cannot show that the wheel holds them all. Here the wheel is built, installed
without dependencies into a new venv whose only other entry on ``sys.path`` is
the test venv's site-packages (through a ``.pth`` line, which does not run that
folder's own ``.pth`` files, so the editable install stays out), and run from
there: the dependencies are the test venv's, every mtd-ros file is the wheel's.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from stack_helpers import TIMEOUT

ROOT = Path(__file__).resolve().parents[1]


def source_packages() -> set[str]:
    """The import names of every package in the source tree, as pyproject.toml maps them."""
    names = {"msgs_json": "mtd_ros.msgs_json", "nodes": "mtd_ros_nodes"}
    found = set(names.values())
    for init in (ROOT / "mtd_ros").rglob("__init__.py"):
        found.add(".".join(init.parent.relative_to(ROOT).parts))
    return found


def test_pyproject_lists_every_package():
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert listed == source_packages()


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("wheel")
    source = work / "src"  # a copy: setuptools would reuse a stale build/ folder of the checkout
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "runs", "*.egg-info", "__pycache__", ".pytest_cache"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(work / "dist"), str(source)], check=True, capture_output=True, timeout=TIMEOUT)
    wheel = next((work / "dist").glob("mtd_ros-*.whl"))
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=TIMEOUT)
    site = Path(subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "zz_test_venv_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--no-deps",
                    "-q", str(wheel)], check=True, capture_output=True, timeout=TIMEOUT)
    return venv


def run_in(venv: Path, cwd: Path, *cmd: str, timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(venv / "bin" / cmd[0]), *cmd[1:]], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_the_wheel_holds_every_source_file(wheel_venv, tmp_path):
    wheel = next(wheel_venv.parent.glob("dist/*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"mtd_ros/{p.relative_to(ROOT / 'mtd_ros')}" for p in (ROOT / "mtd_ros").rglob("*")
                if p.is_file() and p.suffix in (".py", ".json", ".safetensors", ".md") and "__pycache__" not in p.parts}
    expected |= {f"mtd_ros/msgs_json/{p.name}" for p in (ROOT / "msgs_json").iterdir() if p.suffix in (".py", ".json")}
    expected |= {f"mtd_ros_nodes/{p.name}" for p in (ROOT / "nodes").glob("*.py")}
    assert expected <= names, sorted(expected - names)
    where = run_in(wheel_venv, tmp_path, "python", "-c", "import mtd_ros.policies; print(mtd_ros.policies.__file__)")
    assert where.stdout.startswith(str(wheel_venv)), where.stdout + where.stderr


@pytest.mark.slow
def test_evaluate_and_a_one_episode_drive_from_the_wheel(wheel_venv, tmp_path):
    run = run_in(wheel_venv, tmp_path, "mtd", "evaluate", "--policy", "rule", "--tasks", "right", "--episodes", "1",
                 "--quiet")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "rule" in run.stdout and "right" in run.stdout
    run = run_in(wheel_venv, tmp_path, "mtd-launch", "drive", "--tasks", "right", "--episodes", "1",
                 "--bag-dir", str(tmp_path / "bag"), timeout=4 * TIMEOUT)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "success %" in run.stdout and (tmp_path / "bag" / "metadata.yaml").exists()
