"""The node parameter tables of docs/formats.md, written from the parameter dataclasses.

Each table follows a header ``**`/robochlam/<node>`** (`<module>.py`, `<Class>`)`` and lists every
parameter the node declares (``ros.params.ParameterBinding``: a device's settings group field by
field under its parameter names) with its default, range and meaning. The tables are generated,
never edited by hand::

    python -m robochlam_nodes.ros.params_doc docs/formats.md
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from robochlam_nodes.settings import parameter_name

_HEADER = re.compile(r"^\*\*`/robochlam/(\w+)`\*\* \(`(\w+)\.py`, `(\w+)`\)$")
_TABLE_HEAD = ["| parameter | default | range | meaning |", "|---|---|---|---|"]


def _number(value: float) -> str:
    if isinstance(value, int):
        return str(value)
    for name, constant in (("pi/2", math.pi / 2), ("pi", math.pi)):
        if abs(value) == constant:
            return f"{'-' if value < 0 else ''}{name} ({value:.5g})"
    return f"{value:.1f}" if value.is_integer() and abs(value) < 1e6 else f"{value:g}"


def _default(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int | float):
        return _number(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_default(v) for v in value) + "]" if value else "[]"
    return str(value) if value != "" else '""'


def _bound(value: float) -> str:
    return f"{value:g}"


def _fields(config_type: type) -> Iterator[tuple[str, dataclasses.Field, Any]]:
    defaults = config_type()
    for field in dataclasses.fields(config_type):
        default = getattr(defaults, field.name)
        if dataclasses.is_dataclass(default):
            for member in dataclasses.fields(default):
                yield parameter_name(member), member, getattr(default, member.name)
        else:
            yield field.name, field, default


def parameter_rows(config_type: type) -> list[str]:
    """The table rows of a node's parameter dataclass, in declaration order."""
    rows = []
    for name, field, default in _fields(config_type):
        meta = field.metadata.get("ros", {})
        low, high = meta.get("low"), meta.get("high")
        bounds = f"{_bound(low)} .. {_bound(high)}" if low is not None else ""
        meaning = meta.get("description", name) + (" (read-only)" if meta.get("read_only")
                                                   else "")
        meaning = meaning.replace("|", "\\|")  # a literal bar inside a markdown cell
        rows.append(f"| `{name}` | {_default(default)} | {bounds} | {meaning} |")
    return rows


def render_tables(text: str) -> str:
    """``text`` with the table after each node header written anew from its dataclass."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        out.append(line)
        i += 1
        match = _HEADER.match(line)
        if not match:
            continue
        _, module, class_name = match.groups()
        config_type = getattr(importlib.import_module(f"robochlam_nodes.nodes.{module}"),
                              class_name)
        while i < len(lines) and not lines[i].startswith("|"):
            out.append(lines[i])
            i += 1
        while i < len(lines) and lines[i].startswith("|"):
            i += 1
        out += _TABLE_HEAD + parameter_rows(config_type)
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Rewrite the parameter tables of the given markdown files in place."""
    for name in argv if argv is not None else sys.argv[1:]:
        path = Path(name)
        path.write_text(render_tables(path.read_text(encoding="utf-8")), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
