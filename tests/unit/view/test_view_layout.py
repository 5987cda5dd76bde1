"""The committed Foxglove layout is the one the code builds, and every panel is placed."""

import json
from pathlib import Path

from robochlam_nodes.view.layout import build_layout, layout_text, layout_topics

COMMITTED = Path(__file__).resolve().parents[3] / "docs" / "foxglove" / "robochlam_layout.json"


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_the_committed_layout_is_the_built_one():
    assert COMMITTED.read_text() == layout_text(), (
        "regenerate: python -m robochlam_nodes.view.layout docs/foxglove/robochlam_layout.json")


def test_every_panel_is_placed_once_and_the_asked_panels_are_there():
    layout = build_layout()
    leaves = _leaves(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"])
    kinds = {panel.split("!")[0] for panel in leaves}
    assert {"Plot", "Image", "3D", "DiagnosticSummary", "CallService"} <= kinds
    assert layout_topics(layout) == {
        "/robochlam/thrust/measured", "/robochlam/thrust/predicted",
        "/robochlam/comparator/residuals", "/robochlam/camera/image_raw/compressed",
        "/robochlam/tail/markers", "/diagnostics",
    }
    json.dumps(layout, allow_nan=False)


def test_a_namespace_moves_every_topic_and_service():
    layout = build_layout("/rig2")
    assert all(t.startswith("/rig2/") or t == "/diagnostics" for t in layout_topics(layout))
    services = [c["serviceName"] for k, c in layout["configById"].items()
                if k.startswith("CallService")]
    assert all(s.startswith("/rig2/actuator/") for s in services)
