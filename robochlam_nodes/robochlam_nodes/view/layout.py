"""The committed Foxglove layout (``docs/foxglove/robochlam_layout.json``), built here.

The layout is the panel-tree JSON that Foxglove's and Lichtblick's "Import from file" read
(``configById`` + a ``layout`` tree of splits): thrust measured vs predicted, the residuals, the
compressed camera image, the 3D view of the tail markers in tail_base, the diagnostics summary
and service buttons (start, stop, emergency stop). Regenerate the file with
``python -m robochlam_nodes.view.layout docs/foxglove/robochlam_layout.json``; a test checks
that the committed file is what this module builds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from robochlam_nodes.ros.topics import DEFAULT_NAMESPACE as NAMESPACE


def _plot(title: str, series: list[tuple[str, str, str]], window_s: float = 20.0
          ) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title,
        "paths": [
            {"value": value, "enabled": True, "timestampMethod": "headerStamp", "label": label,
             "color": color}
            for value, label, color in series
        ],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": True,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "followingViewWidth": window_s,
        "sidebarDimension": 240,
    }


def _call(name: str, text: str, color: str) -> dict[str, Any]:
    return {"serviceName": name, "requestPayload": "{}", "layout": "horizontal",
            "buttonText": text, "buttonColor": color, "editingMode": False}


def build_layout(namespace: str = NAMESPACE) -> dict[str, Any]:
    """The layout for a graph under ``namespace`` (topics and services as the bridge names them)."""
    ns = namespace.rstrip("/")
    config = {
        "Plot!thrust": _plot("Thrust measured vs predicted [N]", [
            (f"{ns}/thrust/measured.wrench.force.x", "measured", "#1aa34a"),
            (f"{ns}/thrust/predicted.wrench.force.x", "predicted", "#f08c0d"),
        ]),
        "Plot!residuals": _plot("Residuals [N]", [
            (f"{ns}/comparator/residuals.residual_force", "instantaneous", "#6b7280"),
            (f"{ns}/comparator/residuals.residual_mean_force", "period mean", "#c81e1e"),
        ], window_s=60.0),
        "Image!camera": {
            "imageMode": {"imageTopic": f"{ns}/camera/image_raw/compressed"},
            "foxglovePanelTitle": "Camera",
        },
        "3D!tail": {
            "foxglovePanelTitle": "Tail (tail_base): measured green, predicted orange",
            "followTf": "tail_base",
            "followMode": "follow-pose",
            "cameraState": {"perspective": False, "distance": 0.5, "phi": 0.0,
                            "thetaOffset": 90.0, "target": [0.1, 0.0, 0.0],
                            "targetOffset": [0.0, 0.0, 0.0],
                            "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0,
                            "near": 0.001, "far": 100.0},
            "scene": {},
            "topics": {f"{ns}/tail/markers": {"visible": True}},
            "layers": {"grid": {"visible": True, "layerId": "foxglove.Grid", "frameLocked": True,
                                "size": 0.4, "divisions": 8, "lineWidth": 1,
                                "color": "#9ca3af80", "position": [0.0, 0.0, 0.0],
                                "rotation": [0.0, 0.0, 0.0]}},
        },
        "DiagnosticSummary!diagnostics": {"topicToRender": "/diagnostics", "minLevel": 0,
                                          "pinnedIds": [], "hardwareIdFilter": "",
                                          "sortByLevel": True},
        "CallService!start": _call(f"{ns}/actuator/start", "Start", "#1aa34a"),
        "CallService!stop": _call(f"{ns}/actuator/stop", "Stop", "#6b7280"),
        "CallService!estop": _call(f"{ns}/actuator/emergency_stop", "Emergency stop",
                                   "#c81e1e"),
    }
    buttons = {"first": "CallService!start",
               "second": {"first": "CallService!stop", "second": "CallService!estop",
                          "direction": "row", "splitPercentage": 50},
               "direction": "row", "splitPercentage": 33}
    layout = {
        "first": {"first": "Plot!thrust", "second": "Plot!residuals", "direction": "column",
                  "splitPercentage": 60},
        "second": {
            "first": {"first": "Image!camera", "second": "3D!tail", "direction": "row",
                      "splitPercentage": 50},
            "second": {"first": "DiagnosticSummary!diagnostics", "second": buttons,
                       "direction": "column", "splitPercentage": 75},
            "direction": "column",
            "splitPercentage": 55,
        },
        "direction": "row",
        "splitPercentage": 50,
    }
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": layout}


def layout_topics(layout: dict[str, Any]) -> set[str]:
    """Topics the layout's panels read (message paths cut at the first field)."""
    topics: set[str] = set()
    for panel_id, config in layout["configById"].items():
        for path in config.get("paths", []):
            topics.add(path["value"].split(".", 1)[0])
        if "imageMode" in config:
            topics.add(config["imageMode"]["imageTopic"])
        topics.update(config.get("topics", {}))
        if panel_id.startswith("DiagnosticSummary"):
            topics.add(config["topicToRender"])
    return topics


def layout_text(namespace: str = NAMESPACE) -> str:
    """The layout as the committed file holds it (indented JSON, trailing newline)."""
    return json.dumps(build_layout(namespace), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the layout to the path given (default: print it)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv:
        Path(argv[0]).write_text(layout_text(), encoding="utf-8")
    else:
        sys.stdout.write(layout_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
