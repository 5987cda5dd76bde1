"""`robochlam record` / `robochlam replay` as processes: ending by themselves, clear errors."""

import sys

import pytest

from robochlam_nodes.bags.reader import BagReader

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]


@pytest.mark.graph
def test_record_with_duration_ends_by_itself_with_a_bag_of_the_graph_diagnostics(procs, tmp_path):
    bag = tmp_path / "bag"
    actuator = procs.python("actuator", "-m", "robochlam_nodes.nodes.actuator_node")
    record = procs.start("record", [*ROBOCHLAM, "record", str(bag), "--duration", "4",
                                    "--split-duration", "1"])
    code = record.popen.wait(timeout=60)
    assert code == 0, record.output()
    assert actuator.stop() == 0, actuator.output()
    assert "recorded " in record.output()
    with BagReader(bag) as reader:
        topics = reader.topics()
    # Default selection: the namespace's topics and /diagnostics, found while recording.
    assert topics["/robochlam/actuator/actuation"].count > 0
    assert topics["/robochlam/actuator/joint_states"].count > 0
    assert "/diagnostics" in topics
    assert len(list(bag.glob("*.mcap"))) >= 2  # split by duration


@pytest.mark.graph
@pytest.mark.parametrize(
    "argv, message",
    [
        (["replay", "{tmp}/missing"], "ERROR: bag {tmp}/missing does not exist"),
        (["record", "{tmp}", "--storage", "mcap"], "exists already"),
        (["record", "{tmp}/new", "--split-size", "0"], "--split-size must be > 0 B"),
        (["replay", "{tmp}/missing", "--rate", "0"], "rate must be"),
    ],
    ids=["replay-missing-bag", "record-existing-dir", "record-bad-split", "replay-bad-rate"],
)
def test_bad_bags_and_options_give_a_clear_error_and_exit_code_1(procs, tmp_path, argv, message):
    tmp = str(tmp_path)
    proc = procs.start("cli", [*ROBOCHLAM, *[a.format(tmp=tmp) for a in argv]])
    code = proc.popen.wait(timeout=60)
    output = proc.output()
    assert code == 1, output
    assert message.format(tmp=tmp) in output
    assert "Traceback" not in output
