"""A device retried every second says its failure once, then a summary every period."""

from __future__ import annotations

from robochlam_nodes.ros.lifecycle import RetryLog


def test_a_repeated_failure_is_one_line_then_a_summary_every_period() -> None:
    now = {"t": 0.0}
    log = RetryLog(summary_s=30.0, clock=lambda: now["t"])
    lines = []
    for second in range(95):  # a missing device retried every second for 95 s
        now["t"] = float(second)
        lines.append(log.failed("cannot open /dev/ttyACM0"))
    said = [(k, line) for k, line in enumerate(lines) if line is not None]
    assert [k for k, _ in said] == [0, 30, 60, 90]
    assert said[0][1] == "cannot open /dev/ttyACM0"
    assert said[1][1] == ("cannot open /dev/ttyACM0 (still failing: 30 more attempt(s) in 30 s, "
                          "31 in all)")
    now["t"] = 95.5
    assert log.failed("permission denied") == "permission denied", "a new reason is said at once"
    assert log.succeeded() == "succeeded after 96 failed attempt(s)"
    assert log.succeeded() is None
    assert log.failed("cannot open /dev/ttyACM0") == "cannot open /dev/ttyACM0"
