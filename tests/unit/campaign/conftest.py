"""A small virtual campaign (one tail length, both paper wires, 4 frequencies), made once."""

import pytest

from robochlam_nodes.campaign.virtual import paper_datasets
from robochlam_nodes.sweep.plan import SweepSettings

SHORT = SweepSettings(cycles=3, settle_periods=2.0, ramp_periods=1.0, tare_s=0.5, rest_s=0.5)


def small_datasets(frequencies: int = 4):
    return paper_datasets(lengths_m=(0.20,), frequencies=frequencies)


@pytest.fixture(scope="session")
def small_campaign(tmp_path_factory):
    """(folder, campaign file, progress calls) of the small virtual campaign."""
    from robochlam_nodes.campaign.virtual import make_virtual_campaign

    folder = tmp_path_factory.mktemp("campaign") / "virtual"
    calls = []
    path = make_virtual_campaign(folder, small_datasets(), SHORT,
                                 on_dataset=lambda k, n, name: calls.append((k, n, name)))
    return folder, path, calls
