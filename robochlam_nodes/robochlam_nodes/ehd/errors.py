"""Typed errors of the elastohydrodynamic model (``robochlam_nodes.ehd``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class ModelError(RobochlamError):
    """A model request that cannot be served (unknown method, undefined quantity, bad option)."""


class ConvergenceError(ModelError):
    """A time-stepping or iterative solver failed (divergence, non-finite values, no Newton)."""


class TimeBudgetError(ConvergenceError):
    """A method ran out of its time budget before it finished (the partial result is dropped)."""
