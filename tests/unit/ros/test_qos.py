"""Every publisher of the package takes the QoS override parameters: none is made around them."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[3] / "robochlam_nodes" / "robochlam_nodes"


def test_every_publisher_is_made_by_qos_create_publisher():
    # Node.create_publisher without qos_overriding_options declares no qos_overrides.*
    # parameter: only ros/qos.py::create_publisher may call it, with the options.
    direct = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "create_publisher"):
                keywords = {k.arg for k in node.keywords}
                if path.name != "qos.py" or "qos_overriding_options" not in keywords:
                    direct.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert direct == []
