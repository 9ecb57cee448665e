"""The hosts mode of DDS: one run across machines, on addresses the user names.

The loopback profile (``fastdds_loopback.xml``) stays the default. With an address
of this host and the addresses of its peers (``--dds-address IP --dds-peers IP,...``
on ``mtd-launch`` and every node, or ``MTD_DDS_ADDRESS`` / ``MTD_DDS_PEERS``), the
node instead uses a profile made from the loopback one:

- UDPv4 allowed on 127.0.0.1 and this host's address only (the interface
  whitelist): every socket binds there, never on 0.0.0.0;
- discovery by unicast to the initial peers (this host and every peer, the first
  32 participants of the domain on each); no multicast;
- this host's address as the locator it announces, for discovery and for data;
- SHM between the processes of one host, and the loopback profile's lease,
  heartbeat and buffer settings.

Every node of a run on one host must use the same mode: a loopback node and a
hosts node do not discover each other.
"""

from __future__ import annotations

import hashlib
import ipaddress
import os
import socket
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import MutableMapping, Sequence

ADDRESS_VARIABLE = "MTD_DDS_ADDRESS"
PEERS_VARIABLE = "MTD_DDS_PEERS"
NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"


class HostsError(ValueError):
    """A hosts mode that cannot work as given: the message says what to fix."""


def parse_hosts(address: str, peers: str | Sequence[str]) -> tuple[str, list[str]]:
    """This host's address and its peers' (comma separated or a list), checked: IPv4, not loopback."""
    items = [p.strip() for p in (peers.split(",") if isinstance(peers, str) else peers) if p.strip()]
    checked = []
    for what, text in [("--dds-address", address), *(("--dds-peers", p) for p in items)]:
        try:
            ip = ipaddress.IPv4Address(text.strip())
        except ValueError:
            raise HostsError(f"{what}: {text!r} is not an IPv4 address") from None
        if ip.is_loopback or ip.is_unspecified or ip.is_multicast:
            raise HostsError(f"{what}: {text} is not a host's address (loopback, 0.0.0.0 and multicast are not): "
                             "give this host's address on the network the hosts share")
        checked.append(str(ip))
    own, rest = checked[0], [p for p in dict.fromkeys(checked[1:]) if p != checked[0]]
    return own, rest


def check_local(address: str) -> None:
    """Fail fast unless ``address`` is an address of this host (a socket can bind to it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind((address, 0))
        except OSError:
            raise HostsError(f"--dds-address: {address} is not an address of this host (ip -4 addr lists them)") \
                from None


def _locator(parent: ET.Element, address: str) -> None:
    loc = ET.SubElement(parent, f"{{{NS}}}locator")
    ET.SubElement(ET.SubElement(loc, f"{{{NS}}}udpv4"), f"{{{NS}}}address").text = address


def _clear(parent: ET.Element) -> ET.Element:
    for child in list(parent):
        parent.remove(child)
    return parent


def _set_locators(parent: ET.Element, addresses: Sequence[str]) -> None:
    _clear(parent)
    for address in addresses:
        _locator(parent, address)


def hosts_profile(address: str, peers: Sequence[str]) -> str:
    """The hosts profile's XML for this host's ``address`` and its ``peers``."""
    ET.register_namespace("", NS)
    from mtd_ros_nodes import loopback_profile

    tree = ET.parse(loopback_profile())
    root = tree.getroot()
    udp = next(t for t in root.iter(f"{{{NS}}}transport_descriptor")
               if t.findtext(f"{{{NS}}}transport_id") == "mtd_udp_loopback")
    whitelist = _clear(udp.find(f"{{{NS}}}interfaceWhiteList"))
    for a in ("127.0.0.1", address):
        ET.SubElement(whitelist, f"{{{NS}}}address").text = a
    for t in root.iter(f"{{{NS}}}transport_id"):
        if t.text == "mtd_udp_loopback":
            t.text = "mtd_udp_hosts"
    participant = next(root.iter(f"{{{NS}}}participant"))
    participant.set("profile_name", "mtd_hosts")
    builtin = participant.find(f"{{{NS}}}rtps/{{{NS}}}builtin")
    _set_locators(builtin.find(f"{{{NS}}}initialPeersList"), [address, *peers])
    _set_locators(builtin.find(f"{{{NS}}}metatrafficUnicastLocatorList"), [address])
    _set_locators(participant.find(f"{{{NS}}}rtps/{{{NS}}}defaultUnicastLocatorList"), [address])
    ET.indent(root, space="  ")
    comment = (f"\n  mtd-ros hosts profile (mtd_ros_nodes/dds.py): this host {address}, "
               f"peers {', '.join(peers) or 'none'}."
               "\n  UDPv4 on 127.0.0.1 and this host's address only, unicast discovery, no multicast.\n")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<!--{comment}-->\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_hosts_profile(address: str, peers: Sequence[str], folder: Path | None = None) -> Path:
    """Write the hosts profile (once per address and peers) and return its path."""
    text = hosts_profile(address, peers)
    folder = folder or Path(tempfile.gettempdir()) / f"mtd_dds_{os.getuid()}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"hosts_{address}_{hashlib.sha256(text.encode()).hexdigest()[:12]}.xml"
    if not path.exists():
        partial = path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(text)
        partial.replace(path)
    return path


def pop_dds_options(args: list[str]) -> tuple[list[str], str | None, str | None]:
    """``args`` without ``--dds-address IP`` and ``--dds-peers IPS`` (also ``--opt=value``), and their values."""
    rest, found = [], {"--dds-address": None, "--dds-peers": None}
    i = 0
    while i < len(args):
        name, eq, value = args[i].partition("=")
        if name in found:
            if not eq:
                if i + 1 >= len(args):
                    raise HostsError(f"{name} needs a value")
                value, i = args[i + 1], i + 1
            found[name] = value
        else:
            rest.append(args[i])
        i += 1
    return rest, found["--dds-address"], found["--dds-peers"]


def use_hosts(address: str, peers: str | Sequence[str], environ: MutableMapping[str, str] = os.environ) -> Path:
    """Switch this process (and the children it starts) to the hosts profile; its path."""
    own, rest = parse_hosts(address, peers)
    check_local(own)
    from mtd_ros_nodes import PROFILE_VARIABLES

    path = write_hosts_profile(own, rest)
    environ[ADDRESS_VARIABLE], environ[PEERS_VARIABLE] = own, ",".join(rest)
    for name in PROFILE_VARIABLES:
        environ[name] = str(path)
    environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    return path


def apply_dds_options(args: list[str]) -> list[str]:
    """A node's command line without its ``--dds-address`` / ``--dds-peers``, the hosts mode switched on if given."""
    args, address, peers = pop_dds_options(args)
    if address:
        use_hosts(address, peers or "")
    elif peers:
        raise HostsError("--dds-peers goes with --dds-address (this host's own address)")
    return args
