"""Checks of ``robochlam run``'s inputs before any node starts, each failing with one line.

What a node can only judge itself (a parameter's range, a calibration's values, a port) it
reports at its own start as ``ERROR: <node>: <reason>`` (``ros.node_process``); what can be seen
from here is checked here: the params files (readable text, YAML, the ROS params-file shape,
finite numbers) and the output folder of ``--record``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import yaml

from robochlam_nodes.errors import RobochlamError


class PreflightError(RobochlamError):
    """A configuration ``robochlam run`` cannot start with (the text says which and why)."""


def _numbers(value: Any, where: str) -> Iterator[tuple[str, float]]:
    if isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        yield where, float(value)
    elif isinstance(value, list):
        for k, item in enumerate(value):
            yield from _numbers(item, f"{where}[{k}]")


def check_params_file(path: Path) -> None:
    """A ROS params file: ``{node: {ros__parameters: {name: value}}}`` with finite numbers.

    Raises:
        PreflightError: Naming the file and the first problem.
    """
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise PreflightError(f"params file {path} is not a text (YAML) file") from None
    except OSError as exc:
        raise PreflightError(f"cannot read params file {path}: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = " ".join(str(exc).split())
        raise PreflightError(f"params file {path} is not valid YAML: {first}") from None
    if data is None:
        return
    if not isinstance(data, dict):
        raise PreflightError(
            f"params file {path} must map node names to {{ros__parameters: ...}}, "
            f"got a {type(data).__name__}"
        )
    for node, body in data.items():
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict):
            raise PreflightError(
                f"params file {path}: {node!r} must hold a ros__parameters mapping"
            )
        for name, value in body["ros__parameters"].items():
            for where, number in _numbers(value, f"{node}.{name}"):
                if not math.isfinite(number):
                    raise PreflightError(
                        f"params file {path}: {where} is {number} (a finite number is needed)"
                    )


def check_new_folder(path: Path, option: str) -> None:
    """An output folder that must not exist yet (nothing is ever overwritten).

    Raises:
        PreflightError: When it exists, or its parent does not.
    """
    if path.exists():
        raise PreflightError(f"{option} {path} already exists (choose a new folder)")
    if not path.resolve().parent.is_dir():
        raise PreflightError(f"{option} {path}: the folder {path.resolve().parent} does not exist")


def check_run(params: Sequence[Path], record: Path | None, duration_s: float | None) -> None:
    """Every check of ``robochlam run`` that needs no node.

    Raises:
        PreflightError: On the first problem.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and 0.0 < duration_s <= 1e7):
        raise PreflightError(f"--duration must be > 0 s and <= 1e7 s, got {duration_s}")
    for path in params:
        check_params_file(Path(path))
    if record is not None:
        check_new_folder(Path(record), "--record")
