"""Backend tables: one extension point per device kind, chosen by name.

A table maps a backend name to ``"module:Class"``; the module is imported only when its backend
is chosen (so a vendor SDK is needed only by its users). The tables are
``rig.drive.DRIVES`` (motors), ``rig.gauge_source.GAUGES`` (strain gauges) and
``rig.camera_source.CAMERAS`` (camera frame sources). Adding a backend is one class with a
``from_settings(settings)`` constructor and one table entry.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from robochlam_nodes.rig.errors import RigError
from robochlam_nodes.settings import SettingError


def check_backend(table: Mapping[str, str], kind: str, name: str,
                  error: type[RigError] = RigError) -> None:
    """Raise ``error`` naming the registered backends when ``name`` is not in ``table``.

    Args:
        table: The backend table (name -> "module:Class").
        kind: What the backends are, for the message ("drive", "gauge", "camera").
        name: The chosen backend.
        error: The error type to raise.
    """
    if name not in table:
        raise error(f"unknown {kind} backend {name!r}; registered: {', '.join(sorted(table))}")


def check_backend_setting(table: Mapping[str, str], name: str, *others: str,
                          empty: bool = False) -> None:
    """Raise SettingError on ``backend`` unless ``name`` is in ``table`` or one of ``others``.

    The settings' check of a chosen backend (``others``: ``"virtual"``), listing the allowed;
    with ``empty``, an empty name (the backend left to be inferred) is allowed too.
    """
    allowed = (*sorted(table), *others)
    if name not in allowed and not (empty and name == ""):
        choices = ", ".join(allowed) + (" or empty" if empty else "")
        raise SettingError("backend", f"must be one of {choices}, got {name!r}")


def backend_class(table: Mapping[str, str], kind: str, name: str,
                  error: type[RigError] = RigError) -> Any:
    """The class of backend ``name`` of ``table``, imported now (typed by its caller's protocol).

    Raises:
        error: For a name not in the table (the message lists the registered ones), or an
            entry that does not name an importable class.
    """
    check_backend(table, kind, name, error)
    module, _, attribute = table[name].partition(":")
    try:
        cls = getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as exc:
        raise error(f"{kind} backend {name!r} ({table[name]}) cannot be loaded: {exc}") from None
    if not isinstance(cls, type):
        raise error(f"{kind} backend {name!r} ({table[name]}) is not a class")
    return cls


def open_backend(table: Mapping[str, str], kind: str, name: str, settings: object,
                 error: type[RigError] = RigError) -> Any:
    """``from_settings(settings)`` of backend ``name`` of ``table`` (see :func:`backend_class`).

    Raises:
        error: For a name not in the table or an entry that names no class.
    """
    return backend_class(table, kind, name, error).from_settings(settings)
