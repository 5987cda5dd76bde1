"""Typed errors of the live view (``robochlam_nodes.view``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class ViewError(RobochlamError):
    """The bridge or the dashboard cannot start or serve as asked."""


class SchemaError(ViewError):
    """No message or service definition can be built for a type."""


class DecodeError(ViewError):
    """A message that cannot be decoded as its advertised type."""
