"""A frozen gauge and an impostor publisher are reported on /diagnostics and the status line."""

import pytest
from fault_injection import load

faults = load()


@pytest.mark.graph
def test_a_frozen_gauge_and_a_second_thrust_publisher_are_reported(ros, procs):
    result = faults.stall(ros, procs)
    assert result.graph_stops == 0
    assert "stall_latency_s" in result.details and "impostor_latency_s" in result.details, (
        result.notes
    )
    assert result.details["status_line_shows_stall"]
    assert result.details["status_line_shows_impostor"]
