"""Simulated hosts for the hosts-mode tests (and bench/hosts.py): network namespaces joined by a bridge.

Each "host" is a namespace with its own loopback and one address on a private
/24 that exists only inside these namespaces; the bridge lives in a namespace of
its own, so the root namespace (and every real interface) is on no path.
Everything made is deleted in ``close()``, which the fixture calls even when a
test fails. Needs root; where ``ip netns add`` is refused, the tests are skipped
with the reason.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def netns_refused() -> str | None:
    """Why namespaces cannot be made here, or None."""
    name = f"mtdprobe{os.getpid()}"
    try:
        made = _ip("netns", "add", name, check=False)
    except FileNotFoundError:
        return "no `ip` command (iproute2)"
    if made.returncode != 0:
        return f"`ip netns add` refused: {made.stderr.strip()}"
    _ip("netns", "del", name, check=False)
    return None


class Hosts:
    """``n`` namespaces ``<prefix>h0``, ``<prefix>h1``, ... with addresses ``10.<a>.<b>.1``, ``.2``, ..."""

    def __init__(self, n: int, tag: str = "") -> None:
        self.prefix = f"mtd{os.getpid() % 100000}{tag}"
        octets = os.getpid() % 250
        self.subnet = f"10.213.{octets}"
        self.names = [f"{self.prefix}h{i}" for i in range(n)]
        self.addresses = [f"{self.subnet}.{i + 1}" for i in range(n)]
        self.switch = f"{self.prefix}sw"
        self._made: list[str] = []
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _add(self, name: str) -> None:
        _ip("netns", "add", name)
        self._made.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _build(self) -> None:
        self._add(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for i, (name, address) in enumerate(zip(self.names, self.addresses)):
            self._add(name)
            _ip("-n", name, "link", "add", "eth0", "type", "veth", "peer", "name", f"p{i}", "netns", self.switch)
            _ip("-n", self.switch, "link", "set", f"p{i}", "master", "br0")
            _ip("-n", self.switch, "link", "set", f"p{i}", "up")
            _ip("-n", name, "addr", "add", f"{address}/24", "dev", "eth0")
            _ip("-n", name, "link", "set", "eth0", "up")

    def command(self, host: int, args: list[str]) -> list[str]:
        """``args`` run inside host ``host``'s namespace."""
        return ["ip", "netns", "exec", self.names[host], *args]

    def dds(self, host: int) -> list[str]:
        """The hosts-mode options for a node or mtd-launch on host ``host``."""
        peers = [a for i, a in enumerate(self.addresses) if i != host]
        return ["--dds-address", self.addresses[host], "--dds-peers", ",".join(peers)]

    def popen(self, host: int, args: list[str], log: Path, **kwargs) -> subprocess.Popen:
        """``args`` started inside host ``host``, its output to ``log``."""
        out = open(log, "w")
        return subprocess.Popen(self.command(host, args), stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True, **kwargs)

    def close(self) -> None:
        for name in reversed(self._made):  # deleting a namespace deletes the veth ends inside it
            for pid in subprocess.run(["ip", "netns", "pids", name], capture_output=True,
                                      text=True).stdout.split():
                subprocess.run(["kill", "-9", pid], capture_output=True)
            _ip("netns", "del", name, check=False)
        self._made.clear()

