"""The installed package: every entry point resolves, the schemas ship with it."""

import subprocess
import sys
from importlib.metadata import distribution

from mtd_ros.wire import messages


def test_every_entry_point_resolves():
    scripts = [ep for ep in distribution("mtd-ros").entry_points if ep.group == "console_scripts"]
    names = {ep.name for ep in scripts}
    assert {"mtd", "mtd-sim", "mtd-decide", "mtd-record", "mtd-play", "mtd-launch", "mtd-viz"} <= names
    for ep in scripts:
        assert callable(ep.load()), ep.name


def test_schemas_are_package_data():
    for schema in messages.SCHEMAS:
        assert messages.schema_path(schema).endswith(".json")
        messages._validator(schema)


def test_library_never_imports_rclpy():
    """Every module of the library, imported: rclpy is not among what they pulled in."""
    code = ("import importlib, pkgutil, sys, mtd_ros\n"
            "for m in pkgutil.walk_packages(mtd_ros.__path__, 'mtd_ros.'):\n"
            "    if not m.name.endswith('__main__'):\n"
            "        importlib.import_module(m.name)\n"
            "print(len(sys.modules), 'rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[1] == "False" and int(out[0]) > 100


def test_nodes_keep_dds_on_loopback_unless_the_user_chose():
    import os

    from mtd_ros_nodes import PROFILE_VARIABLES, loopback_profile

    code = ("import os, mtd_ros_nodes; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], "
            "os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'), os.environ.get('FASTDDS_DEFAULT_PROFILES_FILE'))")
    clean = {k: v for k, v in os.environ.items()
             if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION", *PROFILE_VARIABLES)}

    def env_of(**extra: str) -> list[str]:
        env = {**clean, **extra}
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                              env=env).stdout.split()

    profile = loopback_profile()
    assert os.path.isfile(profile)
    # by default (or LOCALHOST): the shipped loopback profile, and rmw_fastrtps leaves its locators alone
    assert env_of() == ["SYSTEM_DEFAULT", profile, profile]
    assert env_of(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST") == ["SYSTEM_DEFAULT", profile, profile]
    # the user's choices stand: a wider range, their own profile, another RMW
    assert env_of(ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET") == ["SUBNET", "None", "None"]
    assert env_of(FASTRTPS_DEFAULT_PROFILES_FILE="/my.xml") == ["LOCALHOST", "/my.xml", "None"]
    assert env_of(RMW_IMPLEMENTATION="rmw_cyclonedds_cpp") == ["LOCALHOST", "None", "None"]
