"""Typed errors of the sweep (``robochlam_nodes.sweep``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class SweepError(RobochlamError):
    """A sweep that cannot be planned, run, resumed or reported as asked."""


class SweepPlanError(SweepError):
    """Bad sweep arguments: an unparsable omega list or calL range, an empty plan."""


class SweepStateError(SweepError):
    """A sweep folder whose state file is missing, damaged or belongs to another plan."""


class SweepInterrupted(SweepError):
    """The sweep was asked to stop (SIGINT/SIGTERM or a hook); finished points are kept."""


class BackendError(SweepError):
    """A sweep backend that is not available or failed during a point."""
