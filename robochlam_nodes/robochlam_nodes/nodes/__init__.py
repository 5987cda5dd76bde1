"""Thin rclpy nodes: declare parameters, convert messages, call the science."""

import os
import tempfile
from pathlib import Path

# The namespace every robochlam topic lives under (``robochlam run --namespace`` moves it),
# defined once in the topic table.
from robochlam_nodes.ros.topics import DEFAULT_NAMESPACE as NAMESPACE

#: Node name -> module (``robochlam node NAME``, ``ros2 run robochlam_nodes NAME``).
NODES = {
    "actuator": "robochlam_nodes.nodes.actuator_node",
    "strain_gauge": "robochlam_nodes.nodes.strain_gauge_node",
    "camera": "robochlam_nodes.nodes.camera_node",
    "virtual_rig": "robochlam_nodes.nodes.virtual_rig_node",
    "tail_tracker": "robochlam_nodes.nodes.tracker_node",
    "model": "robochlam_nodes.nodes.model_node",
    "comparator": "robochlam_nodes.nodes.comparator_node",
    "estimator": "robochlam_nodes.nodes.estimator_node",
    "monitor": "robochlam_nodes.nodes.monitor_node",
    "recorder": "robochlam_nodes.nodes.recorder_node",
    "player": "robochlam_nodes.nodes.player_node",
    "view_bridge": "robochlam_nodes.nodes.view_bridge_node",
}


def virtual_device_dir(namespace: str = NAMESPACE) -> Path:
    """Folder of the virtual rig's device files (its ADC pseudo-terminal, its calibration).

    One per user, ROS domain and graph namespace, so parallel graphs on one machine never
    share a device.
    """
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    suffix = "" if namespace == NAMESPACE else "-" + namespace.strip("/").replace("/", "-")
    path = Path(tempfile.gettempdir()) / f"robochlam-{os.getuid()}-domain{domain}{suffix}"
    path.mkdir(mode=0o700, exist_ok=True)
    return path
