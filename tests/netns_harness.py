"""Simulated computers for graph tests: Linux network namespaces joined by a link.

``NetnsLab`` makes ``rig`` and ``analysis`` (joined by a link, 10.231.0.1 and .2, multicast
routed on it) and ``outsider`` (loopback only), each with its own loopback. Names carry this
process's id and a counter, so parallel test sessions never share one; everything is deleted at
exit, even when the test fails. Addresses exist only inside these namespaces.

The link is a veth pair (``link="veth"``), impaired with ``tc netem`` where the kernel has it,
or two TUN devices bridged by ``LinkEmulator`` in this process (``link="emulated"``): a
user-space netem (constant delay, independent random loss each direction, seeded) for kernels
built without sch_netem, like this project's CI machines.
"""

from __future__ import annotations

import collections
import fcntl
import itertools
import os
import random
import select
import shutil
import struct
import subprocess
import threading
import time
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


class NetemUnavailable(RuntimeError):
    """The kernel has no sch_netem (``tc`` says "Specified qdisc kind is unknown")."""


class LinkEmulator:
    """Moves IP packets between two TUN devices with a constant delay and random loss.

    Args:
        fds: The two TUN file descriptors (IFF_TUN | IFF_NO_PI).
        delay_s: One-way delay added to every packet [s].
        loss: Probability that a packet is dropped, each direction independently.
        seed: Seed of the loss draws.
    """

    def __init__(self, fds: tuple[int, int], delay_s: float = 0.0, loss: float = 0.0,
                 seed: int = 20061211) -> None:
        self.fds = fds
        self.delay_s = float(delay_s)
        self.loss = float(loss)
        self.forwarded = [0, 0]
        self.dropped = [0, 0]
        self._rng = random.Random(seed)
        self._queue: collections.deque[tuple[float, int, bytes]] = collections.deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="link-emulator", daemon=True)
        self._thread.start()

    def set(self, delay_s: float, loss: float) -> None:
        """Change the impairment (takes effect for the next packets)."""
        self.delay_s, self.loss = float(delay_s), float(loss)

    def close(self) -> None:
        """Stop forwarding (bounded wait) and close the TUN devices."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        for fd in self.fds:
            os.close(fd)

    def _run(self) -> None:
        a, b = self.fds
        while not self._stop.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, dst, packet = self._queue.popleft()
                try:
                    os.write(dst, packet)
                except OSError:
                    pass  # the device went down with its namespace
            timeout = 0.05 if not self._queue else max(0.0, self._queue[0][0] - now)
            try:
                ready, _, _ = select.select([a, b], [], [], timeout)
            except (OSError, ValueError):
                return
            for src in ready:
                try:
                    packet = os.read(src, 65536)
                except OSError:
                    continue
                k = 0 if src == a else 1
                if self.loss > 0.0 and self._rng.random() < self.loss:
                    self.dropped[k] += 1
                    continue
                self.forwarded[k] += 1
                self._queue.append((time.monotonic() + self.delay_s, b if k == 0 else a, packet))


_TUNSETIFF = 0x400454CA
_IFF_TUN, _IFF_NO_PI = 0x0001, 0x1000


def _open_tun(name: str) -> int:
    fd = os.open("/dev/net/tun", os.O_RDWR)
    fcntl.ioctl(fd, _TUNSETIFF, struct.pack("16sH", name.encode(), _IFF_TUN | _IFF_NO_PI))
    return fd


@dataclass
class NetnsLab:
    """Two linked hosts and an isolated third one."""

    rig: Host
    analysis: Host
    outsider: Host
    emulator: LinkEmulator | None = None

    def netem(self, delay_ms: float = 0.0, loss_percent: float = 0.0) -> None:
        """Impose delay and loss on both directions of the rig-analysis link.

        Raises:
            NetemUnavailable: on a veth link when the kernel has no netem.
        """
        if self.emulator is not None:
            self.emulator.set(delay_ms * 1e-3, loss_percent * 1e-2)
            return
        for host in (self.rig, self.analysis):
            spec = ["delay", f"{delay_ms}ms", "loss", f"{loss_percent}%"]
            try:
                _ip(["ip", "netns", "exec", host.netns, "tc", "qdisc", "replace", "dev",
                     host.interface, "root", "netem", *spec])
            except RuntimeError as error:
                if "qdisc kind is unknown" in str(error):
                    raise NetemUnavailable("this kernel has no tc netem (sch_netem)") from None
                raise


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
def netns_lab(link: str = "veth") -> Iterator[NetnsLab]:
    """Create the three hosts, linked by ``veth`` or ``emulated``; delete them on exit."""
    if link not in ("veth", "emulated"):
        raise ValueError(f"link must be veth or emulated, got {link!r}")
    tag = f"rc{os.getpid() % 100000}n{next(_COUNTER)}"
    names = [f"{tag}{k}" for k in "rao"]
    links = (f"{tag}r", f"{tag}a")  # interface names: at most 15 characters
    made: list[str] = []
    emulator = None
    try:
        for name in names:
            _ip(["ip", "netns", "add", name])
            made.append(name)
            _ip(["ip", "-n", name, "link", "set", "lo", "up"])
        if link == "veth":
            _ip(["ip", "link", "add", links[0], "type", "veth", "peer", "name", links[1]])
        else:
            fds = []
            try:
                for name in links:
                    fds.append(_open_tun(name))
            except OSError:
                for fd in fds:
                    os.close(fd)
                raise
            emulator = LinkEmulator((fds[0], fds[1]))
        for k, (ns, dev) in enumerate(zip(names[:2], links, strict=True)):
            _ip(["ip", "link", "set", dev, "netns", ns])
            _ip(["ip", "-n", ns, "addr", "add", f"{SUBNET}.{k + 1}/24", "dev", dev])
            if link == "emulated":  # one IP datagram per DDS datagram, multicast allowed
                _ip(["ip", "-n", ns, "link", "set", dev, "mtu", "65000", "multicast", "on",
                     "txqueuelen", "10000"])
            _ip(["ip", "-n", ns, "link", "set", dev, "up"])
            _ip(["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", dev])
        yield NetnsLab(
            rig=Host(names[0], links[0], f"{SUBNET}.1"),
            analysis=Host(names[1], links[1], f"{SUBNET}.2"),
            outsider=Host(names[2]),
            emulator=emulator,
        )
    finally:
        if emulator is not None:
            emulator.close()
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
