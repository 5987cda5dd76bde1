"""Shared short sweep settings: high omegas and short timings keep the simulated runs small."""

import pytest

from robochlam_nodes.analysis.tail import paper_tail
from robochlam_nodes.sweep.plan import SweepPlan, SweepSettings

SHORT = SweepSettings(cycles=2, settle_periods=2.0, ramp_periods=1.0, tare_s=0.5, rest_s=0.5)
OMEGAS = (1.31, 2.6, 5.24)


@pytest.fixture
def short_plan() -> SweepPlan:
    return SweepPlan.from_omegas(paper_tail(), SHORT, OMEGAS)
