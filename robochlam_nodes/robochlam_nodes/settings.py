"""Settings described once: the field metadata that the rig file, the backends and the nodes share.

A setting is a dataclass field with :func:`param` metadata: what it is (with its unit), its
range, whether it is fixed at start-up, and the name of the ROS parameter it is, when that
differs from the field's name (the actuator's ``port`` is the actuator node's ``motor_port``).
Each device has one settings dataclass (``rig.drive.DriveSettings``,
``rig.gauge_records.GaugeSettings``, ``rig.camera_source.CameraSettings``): the rig file's
section is read into it by field name, the backend opens its device from it, and the node holds
it as one field of its parameters, declared as ROS parameters by their parameter names
(``ros.params.ParameterBinding``). Nothing here imports ROS.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def param(
    description: str,
    low: float | None = None,
    high: float | None = None,
    *,
    read_only: bool = False,
    name: str | None = None,
) -> dict[str, Any]:
    """Field metadata for a setting: ``field(default=..., metadata=param(...))``.

    Args:
        description: What it is, with its unit, e.g. ``"tail length [m]"``.
        low: Inclusive lower bound (numbers only); both bounds or neither.
        high: Inclusive upper bound.
        read_only: True for parameters fixed at start-up.
        name: The ROS parameter's name when it is not the field's (a device setting held by a
            node beside the node's own parameters).
    """
    if (low is None) != (high is None):
        raise ValueError("param() needs both low and high, or neither")
    return {"ros": {"description": description, "low": low, "high": high,
                    "read_only": read_only, "name": name}}


def parameter_name(field: dataclasses.Field) -> str:
    """The ROS parameter name of a setting (its ``param(name=...)``, else the field's name)."""
    return field.metadata.get("ros", {}).get("name") or field.name


def parameter_names(settings_type: type) -> dict[str, str]:
    """Field name -> ROS parameter name, for every field of a settings dataclass."""
    return {f.name: parameter_name(f) for f in dataclasses.fields(settings_type)}


class SettingError(ValueError):
    """A setting that cannot be used, named by its key.

    Each reader of the settings (the rig file, a node's parameters) says it in its own names.

    Args:
        key: The field's name.
        problem: What is wrong, continuing the key: ``"must be > 0, got -1"``.
    """

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key} {problem}")
        self.key = key
        self.problem = problem

    def named(self, name: str) -> str:
        """The message with the setting called ``name`` (``actuator.port``, ``motor_port``)."""
        return f"{name} {self.problem}"
