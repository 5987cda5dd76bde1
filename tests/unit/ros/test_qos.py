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


def test_the_topics_page_gives_each_topic_its_publisher_qos():
    from robochlam_nodes.ros.topics import TOPICS

    readme = (PACKAGE.parents[1] / "docs" / "topics.md").read_text()
    section = readme.split("### Topics and their QoS", 1)[1].split("\n#", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| `") and len(cells) == 5:
            rows[cells[0].strip("`")] = (cells[1], cells[2], cells[3], int(cells[4]))
    expected = {}
    for name, topic in TOPICS.items():
        qos = topic.qos()
        package, _, kind = topic.type_name.split("/")
        expected[name] = (f"{package}/{kind}", qos.reliability.name.lower(),
                          qos.durability.name.lower(), qos.depth)
    assert rows == expected
