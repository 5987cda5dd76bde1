"""Typed errors of the comparator science (``robochlam_nodes.compare``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class CompareError(RobochlamError):
    """Measurement and prediction cannot be compared as asked."""


class ShapeError(CompareError):
    """Two tail shapes cannot be compared (no overlap, not single-valued in x, too few points)."""
