"""The installed package: every entry point resolves, the schemas ship with it."""

import subprocess
import sys
from importlib.metadata import distribution

from mtd_ros import messages


def test_every_entry_point_resolves():
    scripts = [ep for ep in distribution("mtd-ros").entry_points if ep.group == "console_scripts"]
    names = {ep.name for ep in scripts}
    assert {"mtd", "mtd-sim", "mtd-decide", "mtd-record", "mtd-play", "mtd-launch"} <= names
    for ep in scripts:
        assert callable(ep.load()), ep.name


def test_schemas_are_package_data():
    for schema in messages.SCHEMAS:
        assert messages.schema_path(schema).endswith(".json")
        messages._validator(schema)


def test_library_never_imports_rclpy():
    modules = ["mtd_ros.env", "mtd_ros.simulation", "mtd_ros.evaluation", "mtd_ros.messages", "mtd_ros.bag",
               "mtd_ros.policies", "mtd_ros.cli", "mtd_ros.experts"]
    code = "import sys\n" + "".join(f"import {m}\n" for m in modules) + "print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
