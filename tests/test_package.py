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


def test_nodes_keep_dds_on_loopback_unless_the_user_chose():
    import os

    code = "import os, mtd_ros_nodes.decision; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])"
    env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert out.strip() == "LOCALHOST"
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    assert out.strip() == "SUBNET"
