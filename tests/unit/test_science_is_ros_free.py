"""Every science subpackage imports with rclpy unavailable (pattern: ROS-free science)."""

import pkgutil
import subprocess
import sys
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[2] / "robochlam_nodes" / "robochlam_nodes"
ROS_LAYERS = {"nodes", "ros", "cli"}
#: Modules of a science subpackage that are its ROS adapter (the live-rig sweep backend).
ROS_MODULES = {"robochlam_nodes.sweep.live"}


def _science_modules() -> list[str]:
    names = ["robochlam_nodes.records", "robochlam_nodes.errors", "robochlam_nodes.paths"]
    for info in pkgutil.walk_packages([str(PACKAGE_DIR)], prefix="robochlam_nodes."):
        if info.name.split(".")[1] not in ROS_LAYERS and info.name not in ROS_MODULES:
            names.append(info.name)
    return names


def test_science_subpackages_import_without_rclpy():
    modules = _science_modules()
    # The fit (robochlam fit, the estimator node's science) is science too.
    assert {"robochlam_nodes.fit.data", "robochlam_nodes.fit.fitter"} <= set(modules)
    # The test devices (the pty fakes of the rig's hardware) are plain Python too.
    assert {"robochlam_nodes.devices.pty", "robochlam_nodes.devices.adc",
            "robochlam_nodes.devices.motor",
            "robochlam_nodes.devices.dynamixel_emulator"} <= set(modules)
    code = (
        "import sys\n"
        "for m in ('rclpy', 'rosidl_runtime_py', 'robochlam_msgs', 'geometry_msgs'):\n"
        "    sys.modules[m] = None\n"
        f"sys.path.insert(0, {str(PACKAGE_DIR.parent)!r})\n"
        "import importlib\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print('imported', len(sys.modules))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
