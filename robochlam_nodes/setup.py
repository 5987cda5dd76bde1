"""ament_python package of the robochlam nodes and tools."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "robochlam_nodes"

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
        "console_scripts": [
            "robochlam = robochlam_nodes.cli.main:main",
        ],
    },
)
