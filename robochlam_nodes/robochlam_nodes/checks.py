"""Validation of scalar fields, shared by the records of every science subpackage."""

from __future__ import annotations

import math


def _unit(unit: str) -> str:
    """`` unit`` for a message, or nothing for a dimensionless field."""
    return f" {unit}" if unit else ""


def require_finite(name: str, value: float, unit: str = "") -> float:
    """``value`` as a float; ValueError naming the field if it is not finite."""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number{_unit(unit)}, got {value}")
    return value


def require_positive(name: str, value: float, unit: str = "") -> float:
    """``value`` as a float; ValueError naming the field unless it is finite and > 0."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0{_unit(unit)}, got {value}")
    return value


def require_above_zero(name: str, value: float, unit: str = "") -> float:
    """``value`` as a float; ``ValueError("NAME must be > 0 UNIT, got VALUE")`` unless finite, > 0.

    The short message of the configuration records (the value is shown as given).
    """
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0{_unit(unit)}, got {value}")
    return float(value)
