"""Under two CPU hogs the gauge path delivers every intact ADC sample to a reliable subscriber."""

import pytest
from fault_injection import load

#: Two CPU hogs of its own: run with the machine to itself (`make test`'s last pass).
pytestmark = pytest.mark.alone

faults = load()


@pytest.mark.graph
@pytest.mark.timeout(150)
def test_no_intact_gauge_sample_is_lost_while_both_cores_are_busy(ros, procs):
    result = faults.cpu_load(ros, procs, load_s=15.0)
    assert result.graph_stops == 0
    assert result.details["intact_samples"] > 5000  # the stream ran through the load
    assert result.details["lost_after_reader"] == 0, result.details
