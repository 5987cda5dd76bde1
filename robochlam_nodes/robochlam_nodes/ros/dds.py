"""Which network DDS may use: chosen before rclpy creates a participant.

``loopback`` (the default) loads ``config/fastdds_loopback.xml``: shared memory plus UDPv4 bound
to 127.0.0.1 (discovery multicast joined on the loopback interface only), so nothing leaves the
machine. ``system`` imposes nothing: Fast DDS then uses every interface, as a lab that talks to
the rig over its network wants (or point ``FASTRTPS_DEFAULT_PROFILES_FILE`` at a profile of your
own, which ``system`` keeps).
"""

from __future__ import annotations

import os
from pathlib import Path

from robochlam_nodes.paths import config_file

MODES = ("loopback", "system")
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"  # the Fast DDS 2.x name read by Jazzy's 2.14


def loopback_profile() -> Path:
    """Path of the packaged loopback + shared-memory Fast DDS profile."""
    return config_file("fastdds_loopback.xml")


def dds_environment(mode: str, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment variables that confine DDS as ``mode`` says.

    Args:
        mode: One of ``MODES``.
        base: The environment to start from (default: this process's).

    Returns:
        A new environment mapping; the caller applies it or hands it to child processes.
    """
    if mode not in MODES:
        raise ValueError(f"dds mode must be one of {', '.join(MODES)}, got {mode!r}")
    env = dict(os.environ if base is None else base)
    # LOCALHOST discovery range makes the rmw add an unrestricted UDPv4 transport: never set it.
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    env.pop("FASTDDS_BUILTIN_TRANSPORTS", None)
    if mode == "loopback":
        env[PROFILE_ENV] = str(loopback_profile())
    return env


def apply_dds_mode(mode: str) -> None:
    """Confine DDS in this process (call before ``rclpy.init``).

    An explicit ``FASTRTPS_DEFAULT_PROFILES_FILE`` in the environment wins over ``system``:
    that is how a lab brings its own profile.
    """
    env = dds_environment(mode)
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS", PROFILE_ENV):
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
