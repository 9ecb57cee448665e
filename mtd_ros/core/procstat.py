"""What a running process holds, read from Linux's /proc: memory, file descriptors, sockets.

No dependency (psutil is not needed for three numbers). Used by the loopback test
(every socket of the stack is bound to 127.0.0.1) and the soak (RSS and open
descriptors per node stay flat over 1,000 episodes).
"""

from __future__ import annotations

import ipaddress
import os
import socket
import struct
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Socket:
    protocol: str
    """udp, udp6, tcp or tcp6"""
    address: str
    port: int
    inode: int

    @property
    def loopback(self) -> bool:
        return ipaddress.ip_address(self.address).is_loopback


def rss_bytes(pid: int) -> int:
    """Resident set size of ``pid``."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise ValueError(f"/proc/{pid}/status has no VmRSS (a zombie?)")


def open_fds(pid: int) -> int:
    """Number of open file descriptors of ``pid``."""
    return len(os.listdir(f"/proc/{pid}/fd"))


def socket_inodes(pid: int) -> set[int]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def _address(hex_address: str) -> str:
    """/proc/net's hex address (host byte order, 32-bit words) as text."""
    raw = bytes.fromhex(hex_address)
    words = struct.unpack(f"<{len(raw) // 4}I", raw)
    packed = struct.pack(f">{len(words)}I", *words)
    return socket.inet_ntop(socket.AF_INET if len(packed) == 4 else socket.AF_INET6, packed)


def inet_sockets(pid: int) -> list[Socket]:
    """The IPv4 / IPv6 UDP and TCP sockets ``pid`` holds, with the local address each is bound to."""
    mine = socket_inodes(pid)
    found = []
    for protocol in ("udp", "udp6", "tcp", "tcp6"):
        table = Path(f"/proc/{pid}/net/{protocol}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            inode = int(fields[9])
            if inode in mine:
                address, port = fields[1].split(":")
                found.append(Socket(protocol, _address(address), int(port, 16), inode))
    return found
