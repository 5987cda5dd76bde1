"""Floods of malformed and non-physical messages into a running graph: no node exits."""

import pytest
from fault_injection import load

faults = load()


@pytest.mark.graph
def test_no_malformed_or_unphysical_message_stops_a_node_and_every_one_is_counted(ros, procs):
    result = faults.message(ros, procs, per_kind=20)
    assert result.graph_stops == 0
    assert result.survived == result.tried, result.notes
    counters = result.details["rejected_counters"]
    # The comparator and the monitor take the measured thrust in batches; the flood's node is
    # a second publisher there, so most are counted under that reason (the node tests check
    # each defect's own reason with one publisher).
    for node, topic in (("model", "actuator/actuation"),
                        ("comparator", "thrust/measured_batch"),
                        ("monitor", "thrust/measured_batch"),
                        ("tail_tracker", "camera/image_raw")):
        prefix = f"robochlam/{node}: rejected/{topic}/"
        assert any(k.startswith(prefix) for k in counters), (
            f"{node} {topic} not counted: {counters}"
        )
    assert result.details["largest_skipped_frames"] < 10_000
