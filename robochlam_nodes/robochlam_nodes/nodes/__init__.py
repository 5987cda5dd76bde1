"""Thin rclpy nodes: declare parameters, convert messages, call the science."""

import os
import tempfile
from pathlib import Path

#: The namespace every robochlam topic lives under.
NAMESPACE = "/robochlam"


def virtual_device_dir() -> Path:
    """Folder of the virtual rig's device files (its ADC pseudo-terminal, its calibration).

    One per user and ROS domain, so parallel graphs on one machine never share a device.
    """
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    path = Path(tempfile.gettempdir()) / f"robochlam-{os.getuid()}-domain{domain}"
    path.mkdir(mode=0o700, exist_ok=True)
    return path
