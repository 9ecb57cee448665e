"""rclpy nodes of the stack: thin adapters from topics to mtd_ros objects.

Importing the package keeps DDS on loopback unless the user chose otherwise;
every node module is imported through it, before rclpy loads (``configure_dds``).
"""

from __future__ import annotations

import os
from importlib import resources
from typing import MutableMapping

PROFILE_VARIABLES: tuple[str, ...] = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
"""Fast DDS 2.x reads the first, 3.x the second"""
FASTDDS_RMWS: tuple[str, ...] = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")


def loopback_profile() -> str:
    """Path of the Fast DDS profile shipped with the package: SHM + UDPv4 on 127.0.0.1 only."""
    return str(resources.files("mtd_ros_nodes").joinpath("fastdds_loopback.xml"))


def configure_dds(environ: MutableMapping[str, str] = os.environ) -> None:
    """Keep DDS on this machine unless the user chose otherwise.

    - ``MTD_DDS_ADDRESS`` (and ``MTD_DDS_PEERS``): the hosts mode (``mtd_ros_nodes.dds``),
      a profile for this host's address and its peers'.

    - The user's own Fast DDS profile, a discovery range other than LOCALHOST
      (SUBNET: several hosts), or another RMW: only ``ROS_AUTOMATIC_DISCOVERY_RANGE``
      defaults to LOCALHOST, as before.
    - Otherwise the shipped loopback profile is the default profile, and the
      range becomes SYSTEM_DEFAULT, "as the middleware is configured": rmw_fastrtps'
      own LOCALHOST mode adds a listening locator on every interface (measured:
      sockets on 0.0.0.0 and the host's address), while the profile binds only
      127.0.0.1 and discovers only there (tests/test_stack_loopback.py).
    """
    from mtd_ros_nodes.dds import ADDRESS_VARIABLE, PEERS_VARIABLE, use_hosts

    if environ.get(ADDRESS_VARIABLE):
        use_hosts(environ[ADDRESS_VARIABLE], environ.get(PEERS_VARIABLE, ""), environ)
        return
    chosen = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "LOCALHOST"
    own_profile = any(environ.get(name) for name in PROFILE_VARIABLES)
    if chosen != "LOCALHOST" or own_profile or environ.get("RMW_IMPLEMENTATION", "") not in FASTDDS_RMWS:
        environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        return
    for name in PROFILE_VARIABLES:
        environ[name] = loopback_profile()
    environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"


configure_dds()
