"""Typed errors of the parameter fit (``robochlam_nodes.fit``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class FitError(RobochlamError):
    """The fit cannot be done as asked (unreadable bag, failed model)."""


class UnderdeterminedError(FitError):
    """The data cannot determine the parameters (one condition, no shapes, tail out of frame)."""


class FitCancelled(FitError):
    """A fit abandoned on request (a node shutting down)."""
