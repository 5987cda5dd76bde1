"""Simulated computers for graph tests: Linux network namespaces joined by a veth pair.

``NetnsLab`` makes ``rig`` and ``analysis`` (joined by a veth link, 10.231.0.1 and .2, multicast
routed on it) and ``outsider`` (loopback only), each with its own loopback. Names carry this
process's id and a counter, so parallel test sessions never share one; everything is deleted at
exit, even when the test fails. Addresses exist only inside these namespaces.
"""

from __future__ import annotations

import itertools
import os
import shutil
import subprocess
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

_COUNTER = itertools.count()
SUBNET = "10.231.0"


@dataclass(frozen=True)
class Host:
    """One simulated computer: a network namespace, its link to the other host (if any)."""

    netns: str
    interface: str = ""
    address: str = ""

    def argv(self, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside this host's namespace."""
        return ["ip", "netns", "exec", self.netns, *argv]


@dataclass(frozen=True)
class NetnsLab:
    """Two linked hosts and an isolated third one."""

    rig: Host
    analysis: Host
    outsider: Host

    def netem(self, delay_ms: float = 0.0, loss_percent: float = 0.0) -> None:
        """Impose delay and loss on both directions of the rig-analysis link (tc netem)."""
        for host in (self.rig, self.analysis):
            spec = ["delay", f"{delay_ms}ms", "loss", f"{loss_percent}%"]
            _ip(["ip", "netns", "exec", host.netns, "tc", "qdisc", "replace", "dev",
                 host.interface, "root", "netem", *spec])


    def no_multicast(self) -> None:
        """Take multicast off the link (a network where only unicast discovery works)."""
        for host in (self.rig, self.analysis):
            _ip(["ip", "-n", host.netns, "route", "del", "224.0.0.0/4", "dev", host.interface])
            _ip(["ip", "-n", host.netns, "link", "set", host.interface, "multicast", "off"])


def why_unavailable() -> str | None:
    """Why network namespaces cannot be made here (None when they can)."""
    if os.geteuid() != 0:
        return "network namespaces need root (CI and the development machines run as root)"
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            return f"'{tool}' is not installed (Debian: iproute2)"
    probe = f"rcprobe{os.getpid() % 100000}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot create a network namespace here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(argv: Sequence[str]) -> None:
    done = subprocess.run(list(argv), capture_output=True, text=True, timeout=20)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {done.stderr.strip()}")


@contextmanager
def netns_lab() -> Iterator[NetnsLab]:
    """Create the three hosts; delete them (and their link) on exit."""
    tag = f"rc{os.getpid() % 100000}n{next(_COUNTER)}"
    names = [f"{tag}{k}" for k in "rao"]
    links = (f"{tag}r", f"{tag}a")  # interface names: at most 15 characters
    made: list[str] = []
    try:
        for name in names:
            _ip(["ip", "netns", "add", name])
            made.append(name)
            _ip(["ip", "-n", name, "link", "set", "lo", "up"])
        _ip(["ip", "link", "add", links[0], "type", "veth", "peer", "name", links[1]])
        for k, (ns, link) in enumerate(zip(names[:2], links, strict=True)):
            _ip(["ip", "link", "set", link, "netns", ns])
            _ip(["ip", "-n", ns, "addr", "add", f"{SUBNET}.{k + 1}/24", "dev", link])
            _ip(["ip", "-n", ns, "link", "set", link, "up"])
            _ip(["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", link])
        yield NetnsLab(
            rig=Host(names[0], links[0], f"{SUBNET}.1"),
            analysis=Host(names[1], links[1], f"{SUBNET}.2"),
            outsider=Host(names[2]),
        )
    finally:
        for name in made:
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=20)


def udp_sockets_in_namespace(pids: Sequence[int]) -> list[tuple[int, str, int]]:
    """(pid, local address, port) of the processes' UDP sockets, read in their own namespace."""
    found = []
    for pid in pids:
        inodes = set()
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
            lines = Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            parts = line.split()
            if parts[9] in inodes:
                hex_ip, hex_port = parts[1].split(":")
                address = ".".join(str(b) for b in bytes.fromhex(hex_ip)[::-1])
                found.append((pid, address, int(hex_port, 16)))
    return found
