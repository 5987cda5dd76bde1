"""docs/formats.md's node parameter tables are the parameter dataclasses, written out."""

import dataclasses
import re
from pathlib import Path

from robochlam_nodes.ros.params_doc import parameter_rows, render_tables


@dataclasses.dataclass(frozen=True)
class _Pump:
    port: str = dataclasses.field(default="", metadata={"ros": {"description": "port",
                                                               "name": "pump_port"}})


@dataclasses.dataclass(frozen=True)
class _Node:
    rate_hz: float = dataclasses.field(default=10.0, metadata={"ros": {
        "description": "rate [Hz] | per s", "low": 1.0, "high": 100.0, "read_only": True}})
    pump: _Pump = dataclasses.field(default_factory=_Pump)


def test_rows_list_a_settings_group_under_its_parameter_names_with_ranges():
    assert parameter_rows(_Node) == [
        "| `rate_hz` | 10.0 | 1 .. 100 | rate [Hz] \\| per s (read-only) |",
        '| `pump_port` | "" |  | port |',
    ]


def test_the_committed_tables_are_the_ones_the_dataclasses_give():
    path = Path(__file__).resolve().parents[3] / "docs" / "formats.md"
    text = path.read_text(encoding="utf-8")
    assert len(re.findall(r"^\*\*`/robochlam/\w+`\*\* \(", text, re.M)) >= 12
    assert render_tables(text) == text, (
        "docs/formats.md's parameter tables are stale: "
        "python -m robochlam_nodes.ros.params_doc docs/formats.md")
