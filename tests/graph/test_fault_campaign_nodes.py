"""The fault campaign's node families in every CI run: a sample of each on one graph, bounded
(bench/faults.py ``sample``; the whole campaign is ``python bench/faults.py --full``).

Signals (SIGSTOP of the tracker and the gauge, SIGKILL of the gauge), every kind of malformed
message on the inputs, bad parameters and bad service requests: 0 graph stops, 0 hangs, every
bad request refused with a reason, every gap in a stream's stamps (what a stopped node lost)
reported with its length, no false second publisher after the kill."""

import pytest
from fault_injection import load

faults = load()


@pytest.mark.graph
@pytest.mark.timeout(300)  # one graph start-up and ~60 s of faults, on a loaded machine
def test_a_sample_of_each_node_fault_family_stops_nothing_and_hangs_nothing(ros, procs):
    result = faults.sample(ros, procs)
    assert result.graph_stops == 0
    assert not result.details.get("hangs"), result.notes
    assert result.survived == result.tried, result.notes
    assert all(result.details["checks"].values()), result.details["checks"]
    # A stop long enough to lose shapes (the tracker's queue holds a few frames): reported.
    gap = result.details["tracker_gap_s"]
    assert gap["received"] > 1.0 and gap["reported"] is not None, gap
    assert result.details["status_line_shows_gap"]
    assert result.details["strain_gauge_kill"]["false_publisher_reports"] == 0
