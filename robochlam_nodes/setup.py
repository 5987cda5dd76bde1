"""ament_python package of the robochlam nodes and tools."""

import ast
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "robochlam_nodes"
# The node table, read without importing the package (its modules need rclpy).
_NODES_SOURCE = Path(__file__).parent / PACKAGE / "nodes" / "__init__.py"
_table = ast.parse(_NODES_SOURCE.read_text()).body
NODES: dict[str, str] = next(
    ast.literal_eval(n.value)
    for n in _table
    if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "NODES"
)

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*")),
        # The robochlam command on PATH: the console scripts are in lib/robochlam_nodes
        # (setup.cfg), which install/setup.bash does not put on PATH.
        ("bin", ["bin/robochlam"]),
    ],
    package_data={PACKAGE: ["ehd/data/*.json", "view/static/*"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="robochlam",
    description="Nodes, elastohydrodynamic model, tracker and tools of the robochlam rig.",
    license="Apache-2.0",
    entry_points={
        # One executable per node in lib/robochlam_nodes (setup.cfg), where ``ros2 run
        # robochlam_nodes NAME`` finds it (the names are robochlam_nodes.nodes.NODES), and the
        # robochlam command, reached on PATH through bin/robochlam.
        "console_scripts": [
            "robochlam = robochlam_nodes.cli.main:main",
            *(f"{name} = {module}:main" for name, module in NODES.items()),
        ],
    },
)
