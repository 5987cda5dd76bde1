"""Typed errors of the offline analysis (``robochlam_nodes.analysis``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class AnalysisError(RobochlamError):
    """The bag cannot be analysed as asked (missing topics, no steady actuation, no cycles)."""


class TailDescriptionError(AnalysisError, ValueError):
    """A tail description file that is missing, unreadable or inconsistent."""
