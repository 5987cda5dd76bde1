"""Floods of malformed and non-physical messages into a running graph: no node exits."""

import pytest
from fault_injection import load

faults = load()


@pytest.mark.graph
def test_no_malformed_or_unphysical_message_stops_a_node_and_every_one_is_counted(ros, procs):
    result = faults.message(ros, procs, per_kind=20)
    assert result.graph_stops == 0
    assert result.survived == result.tried, result.notes
    counters = result.details["malformed_counters"]
    for node, key in (("model", "malformed_actuation"),
                      ("comparator", "malformed_thrust_measured"),
                      ("monitor", "malformed_thrust_measured"),
                      ("tail_tracker", "malformed_images")):
        assert any(k == f"robochlam/{node}: {key}" for k in counters), (
            f"{node} {key} not counted: {counters}"
        )
    assert result.details["largest_skipped_frames"] < 10_000
