"""Typed errors of the campaign (``robochlam_nodes.campaign``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class CampaignError(RobochlamError):
    """A campaign that cannot be read, made, run or reported as asked."""


class CampaignFileError(CampaignError, ValueError):
    """A campaign file (or folder of sweeps) that is missing, malformed or inconsistent."""


class CampaignInterrupted(CampaignError):
    """The campaign was asked to stop; every finished bag is kept in the cache."""
