"""The hosts mode's Fast DDS profile, made without ROS (mtd_ros_nodes.dds)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from mtd_ros_nodes.dds import NS, HostsError, check_local, hosts_profile, parse_hosts, pop_dds_options, write_hosts_profile


def texts(root: ET.Element, path: str) -> list[str]:
    """The texts at ``path`` (tags without the profile's XML namespace)."""
    return [e.text for e in root.iterfind(re.sub(r"(\w+)", r"d:\1", path), {"d": NS})]


def test_the_hosts_profile_binds_this_host_and_loopback_and_discovers_the_peers_by_unicast():
    root = ET.fromstring(hosts_profile("10.1.0.1", ["10.1.0.2", "10.1.0.3"]))
    assert texts(root, ".//transport_descriptor/interfaceWhiteList/address") == ["127.0.0.1", "10.1.0.1"]
    builtin = ".//participant/rtps/builtin"
    assert texts(root, f"{builtin}/initialPeersList/locator/udpv4/address") == ["10.1.0.1", "10.1.0.2", "10.1.0.3"]
    assert texts(root, f"{builtin}/metatrafficUnicastLocatorList/locator/udpv4/address") == ["10.1.0.1"]
    assert texts(root, ".//participant/rtps/defaultUnicastLocatorList/locator/udpv4/address") == ["10.1.0.1"]
    assert not list(root.iter(f"{{{NS}}}metatrafficMulticastLocatorList"))  # no multicast
    assert texts(root, ".//participant/rtps/useBuiltinTransports") == ["false"]
    # the loopback profile's SHM, lease and heartbeat settings stay
    assert texts(root, ".//participant/rtps/userTransports/transport_id") == ["mtd_shm", "mtd_udp_hosts"]
    assert texts(root, f"{builtin}/discovery_config/leaseDuration/sec") == ["4"]
    assert texts(root, ".//data_writer/times/heartbeatPeriod/nanosec") == ["100000000"]


def test_addresses_are_checked_and_peers_deduplicated():
    assert parse_hosts("10.1.0.1", "10.1.0.2, 10.1.0.1,10.1.0.2") == ("10.1.0.1", ["10.1.0.2"])
    for address, peers, message in [("localhost", "", "'localhost' is not an IPv4 address"),
                                    ("10.1.0.1", "0.0.0.0", "0.0.0.0 is not a host's address"),
                                    ("10.1.0.1", "239.255.0.1", "is not a host's address"),
                                    ("10.1.0.1", "10.1.0", "'10.1.0' is not an IPv4 address")]:
        with pytest.raises(HostsError, match=message):
            parse_hosts(address, peers)


def test_dds_options_are_taken_out_of_a_node_command_line():
    args = ["prog", "--ros-args", "-p", "a:=1", "--dds-address", "10.1.0.1", "--dds-peers=10.1.0.2"]
    assert pop_dds_options(args) == (["prog", "--ros-args", "-p", "a:=1"], "10.1.0.1", "10.1.0.2")
    with pytest.raises(HostsError, match="--dds-peers needs a value"):
        pop_dds_options(["prog", "--dds-peers"])


def test_the_profile_file_is_written_once_per_hosts(tmp_path):
    first = write_hosts_profile("10.1.0.1", ["10.1.0.2"], tmp_path)
    assert write_hosts_profile("10.1.0.1", ["10.1.0.2"], tmp_path) == first
    assert write_hosts_profile("10.1.0.1", ["10.1.0.3"], tmp_path) != first
    ET.parse(first)


def test_a_node_process_in_hosts_mode_uses_the_hosts_profile():
    """MTD_DDS_ADDRESS (what mtd-launch --dds-address hands its nodes) wins over the loopback default."""
    from mtd_ros_nodes import PROFILE_VARIABLES

    code = "import os, mtd_ros_nodes; print(os.environ['FASTDDS_DEFAULT_PROFILES_FILE'])"
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    env.update(MTD_DDS_ADDRESS="127.0.0.2", MTD_DDS_PEERS="")  # 127/8 but not 127.0.0.1: refused as loopback
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode != 0 and "is not a host's address" in out.stderr


@pytest.mark.parametrize("entry", ["mtd-decide", "mtd-sim", "mtd-record", "mtd-play"])
def test_a_node_given_an_address_of_no_interface_here_exits_2_saying_so(entry):
    address = "203.0.113.77"  # TEST-NET-3: on no interface of a test machine (checked, so nothing is sent)
    with pytest.raises(HostsError):
        check_local(address)
    exe = os.path.join(os.path.dirname(sys.executable), entry)
    out = subprocess.run([exe, "--dds-address", address, "--dds-peers", "203.0.113.78"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"{address} is not an address of this host" in out.stdout + out.stderr
