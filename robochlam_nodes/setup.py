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
    ],
    package_data={PACKAGE: ["ehd/data/*.json", "view/static/*"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="robochlam",
    description="Nodes, elastohydrodynamic model, tracker and tools of the robochlam rig.",
    license="Apache-2.0",
    entry_points={
        # One script per node (the ``ros2 run robochlam_nodes NAME`` convention; the names are
        # robochlam_nodes.nodes.NODES) and the robochlam command.
        "console_scripts": [
            "robochlam = robochlam_nodes.cli.main:main",
            *(f"{name} = {module}:main" for name, module in NODES.items()),
        ],
    },
)
