"""Which network DDS may use: chosen before rclpy creates a participant.

Modes (``robochlam --dds MODE`` or ``ROBOCHLAM_DDS``):

``loopback`` (the default)
    ``config/fastdds_loopback.xml``: shared memory plus UDPv4 bound to 127.0.0.1 (discovery
    multicast joined on the loopback interface only), so nothing leaves the machine.
``system``
    Imposes nothing: the user's environment is kept as it is (``FASTRTPS_DEFAULT_PROFILES_FILE``,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS``, ``FASTDDS_BUILTIN_TRANSPORTS``, ...),
    and ``describe_environment`` reports every ROS_/FASTDDS_/FASTRTPS_ variable at start.
``interface:NAME[,NAME]``
    A generated profile: shared memory, UDPv4 bound to loopback plus the IPv4 addresses of the
    named interfaces; multicast discovery on them.
``peers:ADDR[,ADDR]``
    A generated profile for networks without multicast: unicast discovery only, sent to the
    given peers and to this machine's loopback (its other robochlam processes); UDPv4 bound to
    loopback plus the local address that routes to each peer.

The generated profiles raise the UDP socket buffers (``SOCKET_BUFFER_BYTES``): a 720x480 camera
frame is ~350 kB, six 64 kB datagrams, and with the kernel's default ~200 kB receive buffer a
burst of frames overflows it and whole frames are lost (measured in ``bench/two_hosts.py``). The
kernel caps the request at ``net.core.rmem_max`` / ``wmem_max``: raise those on both computers
(docs/operations.md, "Running on two computers").
"""

from __future__ import annotations

import fcntl
import hashlib
import ipaddress
import os
import socket
import struct
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from robochlam_nodes.paths import config_file

KINDS = ("loopback", "system", "interface", "peers")
#: Kept for callers that list the plain modes.
MODES = KINDS
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"  # the Fast DDS 2.x name read by Jazzy's 2.14
#: Variables that would widen a confined mode (see STACK: LOCALHOST adds an unrestricted UDP).
WIDENING_VARIABLES = (
    "ROS_AUTOMATIC_DISCOVERY_RANGE",
    "ROS_STATIC_PEERS",
    "FASTDDS_BUILTIN_TRANSPORTS",
)
#: Requested UDP send/receive buffer of the generated profiles [bytes].
SOCKET_BUFFER_BYTES = 4 * 1024 * 1024
#: Participants per host reached by unicast discovery (one per robochlam process, with room).
MAX_PARTICIPANTS_PER_HOST = 32
_SIOCGIFADDR = 0x8915


def escape(text: str) -> str:
    """``text`` as XML character data.

    ``xml.sax.saxutils.escape`` would do, but importing it imports urllib.request and with it
    ssl: ~8 MB in every node process.
    """
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


@dataclass(frozen=True, slots=True)
class DdsMode:
    """A parsed ``--dds`` value.

    Attributes:
        kind: One of ``KINDS``.
        values: Interface names (``interface``) or peer IPv4 addresses (``peers``).
    """

    kind: str
    values: tuple[str, ...] = ()

    def __str__(self) -> str:
        return self.kind if not self.values else f"{self.kind}:{','.join(self.values)}"


def parse_dds_mode(text: str | DdsMode) -> DdsMode:
    """Parse ``loopback``, ``system``, ``interface:IF[,IF]`` or ``peers:ADDR[,ADDR]``.

    Raises:
        ValueError: naming what is wrong (unknown kind, missing or malformed list).
    """
    if isinstance(text, DdsMode):
        return text
    kind, sep, rest = text.strip().partition(":")
    usage = "loopback, system, interface:NAME[,NAME] or peers:ADDR[,ADDR]"
    if kind not in KINDS:
        raise ValueError(f"dds mode must be one of {usage}, got {text!r}")
    values = tuple(v.strip() for v in rest.split(",") if v.strip()) if sep else ()
    if kind in ("loopback", "system"):
        if sep:
            raise ValueError(f"dds mode {kind!r} takes no list, got {text!r}")
        return DdsMode(kind)
    if not values:
        raise ValueError(f"dds mode {kind!r} needs a list: {kind}:... (got {text!r})")
    if kind == "peers":
        for value in values:
            try:
                ipaddress.IPv4Address(value)
            except ValueError:
                raise ValueError(f"dds peers: {value!r} is not an IPv4 address") from None
    return DdsMode(kind, values)


def loopback_profile() -> Path:
    """Path of the packaged loopback + shared-memory Fast DDS profile."""
    return config_file("fastdds_loopback.xml")


def interface_address(name: str) -> str:
    """The IPv4 address of the network interface ``name`` (Linux).

    Raises:
        ValueError: when the interface does not exist or has no IPv4 address.
    """
    names = {n for _, n in socket.if_nameindex()}
    if name not in names:
        raise ValueError(
            f"dds interface {name!r} does not exist here (interfaces: {', '.join(sorted(names))})"
        )
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        request = struct.pack("256s", name.encode()[:15])
        try:
            reply = fcntl.ioctl(sock.fileno(), _SIOCGIFADDR, request)
        except OSError:
            raise ValueError(f"dds interface {name!r} has no IPv4 address") from None
    return socket.inet_ntoa(reply[20:24])


def route_source_address(peer: str) -> str:
    """The local IPv4 address this machine would use to reach ``peer`` (no packet is sent).

    Raises:
        ValueError: when there is no route to the peer.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.connect((peer, 7400))  # UDP connect only picks a route
        except OSError as error:
            raise ValueError(f"dds peers: no route to {peer}: {error.strerror}") from None
        return str(sock.getsockname()[0])


def fastdds_profile(
    addresses: Sequence[str],
    peers: Sequence[str] = (),
    socket_buffer_bytes: int | None = SOCKET_BUFFER_BYTES,
    shared_memory: bool = True,
) -> str:
    """Fast DDS XML of a confined participant.

    Args:
        addresses: Local IPv4 addresses the UDP transport may bind (127.0.0.1 is always added).
        peers: Unicast discovery peers; when given, multicast discovery is switched off and
            127.0.0.1 is a peer too (this machine's other processes).
        socket_buffer_bytes: UDP send and receive buffer requested [bytes]; None leaves the
            kernel's default (used by the benchmark to show why the default is not enough).
        shared_memory: Offer the shared-memory transport too (False: UDPv4 only, see
            ``dds_environment``).

    Returns:
        The profile text (default participant profile, builtin transports off).
    """
    bound = ["127.0.0.1", *(a for a in addresses if a != "127.0.0.1")]
    whitelist = "".join(f"<address>{escape(a)}</address>" for a in dict.fromkeys(bound))
    builtin = ""
    if peers:
        locators = "".join(
            f"<locator><udpv4><address>{escape(p)}</address></udpv4></locator>"
            for p in dict.fromkeys(["127.0.0.1", *peers])
        )
        builtin = (
            "<builtin><initialPeersList>" + locators + "</initialPeersList>"
            "<metatrafficUnicastLocatorList><locator/></metatrafficUnicastLocatorList></builtin>"
        )
    buffers = participant_buffers = ""
    if socket_buffer_bytes is not None:
        n = int(socket_buffer_bytes)
        buffers = f"<sendBufferSize>{n}</sendBufferSize><receiveBufferSize>{n}</receiveBufferSize>"
        participant_buffers = (
            f"<sendSocketBufferSize>{n}</sendSocketBufferSize>"
            f"<listenSocketBufferSize>{n}</listenSocketBufferSize>"
        )
    shm = shm_id = ""
    if shared_memory:
        shm = ("<transport_descriptor><transport_id>robochlam_shm</transport_id>"
               "<type>SHM</type></transport_descriptor>")
        shm_id = "<transport_id>robochlam_shm</transport_id>"
    what = "shared memory, UDPv4" if shared_memory else "UDPv4 (no shared memory)"
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- Generated by robochlam: {what} on the listed addresses only. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      {shm}
      <transport_descriptor>
        <transport_id>robochlam_udp</transport_id>
        <type>UDPv4</type>
        {buffers}
        <maxInitialPeersRange>{MAX_PARTICIPANTS_PER_HOST}</maxInitialPeersRange>
        <interfaceWhiteList>{whitelist}</interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="robochlam_confined" is_default_profile="true">
      <rtps>
        {builtin}
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          {shm_id}
          <transport_id>robochlam_udp</transport_id>
        </userTransports>
        {participant_buffers}
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def _write_profile(text: str) -> Path:
    """Write a generated profile once per content (children share the file)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "robochlam-dds"
    folder.mkdir(exist_ok=True)
    path = folder / f"profile-{digest}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path


def profile_for(mode: DdsMode, shared_memory: bool = True) -> Path | None:
    """The profile file a mode loads (None for ``system``); see ``dds_environment``."""
    if mode.kind == "loopback":
        if shared_memory:
            return loopback_profile()
        return _write_profile(fastdds_profile([], shared_memory=False))
    if mode.kind == "interface":
        return _write_profile(fastdds_profile([interface_address(n) for n in mode.values],
                                              shared_memory=shared_memory))
    if mode.kind == "peers":
        local = [route_source_address(p) for p in mode.values]
        return _write_profile(fastdds_profile(local, peers=mode.values,
                                              shared_memory=shared_memory))
    return None


def dds_environment(
    mode: str | DdsMode, base: Mapping[str, str] | None = None, shared_memory: bool = True
) -> dict[str, str]:
    """Environment variables that confine DDS as ``mode`` says.

    ``system`` returns the environment unchanged. The confined modes set the profile and drop the
    variables that would widen it (``WIDENING_VARIABLES``).

    ``shared_memory=False`` confines the same way over UDPv4 alone: ``robochlam run`` restarts a
    killed node process so. With Fast DDS 2.14, a process that replaces one killed by SIGKILL
    can match every publisher yet receive no best-effort sample over shared memory from the
    processes that outlived the old one (not every time: in 1 of 3 kills by hand and 1 or 2 of 6
    runs of the graph test; thrust/measured then stayed silent in the restarted analysis process for
    45 s while the reliable streams came back; upstream eProsima/Fast-DDS issue 5053). Over
    UDPv4 the restarted process heard every stream again in 13 of 13 runs of the graph test.

    Args:
        mode: A ``--dds`` value (see ``parse_dds_mode``).
        base: The environment to start from (default: this process's).
        shared_memory: Offer the shared-memory transport besides UDPv4.

    Returns:
        A new environment mapping; the caller applies it or hands it to child processes.
    """
    parsed = parse_dds_mode(mode)
    env = dict(os.environ if base is None else base)
    if parsed.kind == "system":
        return env
    for key in WIDENING_VARIABLES:
        env.pop(key, None)
    profile = profile_for(parsed, shared_memory)
    assert profile is not None
    env[PROFILE_ENV] = str(profile)
    return env


def describe_environment(mode: str | DdsMode, env: Mapping[str, str] | None = None) -> str:
    """One line naming the DDS mode and every DDS-related variable in force (for the start)."""
    parsed = parse_dds_mode(mode)
    env = os.environ if env is None else env
    keys = sorted(k for k in env if k.startswith(("ROS_", "FASTDDS_", "FASTRTPS_", "RMW_")))
    shown = ", ".join(f"{k}={env[k]}" for k in keys) or "no ROS_/FASTDDS_ variables set"
    return f"DDS {parsed}: {shown}"


def apply_dds_mode(mode: str | DdsMode) -> None:
    """Confine DDS in this process (call before ``rclpy.init``).

    ``system`` changes nothing: an explicit ``FASTRTPS_DEFAULT_PROFILES_FILE`` (or any other
    variable) of the user stays in force; that is how a lab brings its own profile.
    """
    env = dds_environment(mode)
    for key in (*WIDENING_VARIABLES, PROFILE_ENV):
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
