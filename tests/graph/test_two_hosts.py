"""The rig and the analysis on two computers: network namespaces joined by a veth pair.

The rig role (actuator, virtual rig, strain gauge, tracker) runs in one namespace, the analysis
role (model, comparator, monitor) with ``--record`` in the other, over ``--dds interface:...``
(multicast discovery on the link) and ``--dds peers:...`` (unicast discovery, multicast off on
the link). A third namespace sees nothing of the graph on its loopback.
"""

import sys
from pathlib import Path

import pytest
from netns_harness import NetnsLab, netns_lab, udp_sockets_in_namespace, why_unavailable

from robochlam_nodes.bags.reader import BagReader
from ros_harness import descendants, wait_for_output

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
PROBE = str(Path(__file__).with_name("topic_probe_child.py"))
RUN_S = 30

_WHY = why_unavailable()
pytestmark = [
    pytest.mark.graph,
    pytest.mark.slow,
    pytest.mark.skipif(_WHY is not None, reason=f"two-host test skipped: {_WHY}"),
]


@pytest.fixture
def lab():
    with netns_lab() as made:
        yield made


def _dds(lab: NetnsLab, discovery: str) -> tuple[str, str]:
    if discovery == "interface":
        return f"interface:{lab.rig.interface}", f"interface:{lab.analysis.interface}"
    lab.no_multicast()
    return f"peers:{lab.analysis.address}", f"peers:{lab.rig.address}"


def _topic_counts(bag: Path) -> dict[str, int]:
    with BagReader(bag) as reader:
        return {name: topic.count for name, topic in reader.topics().items()}


@pytest.mark.parametrize("discovery", ["interface", "peers"])
def test_rig_and_analysis_roles_on_two_hosts_record_the_whole_graph(lab, procs, tmp_path,
                                                                     discovery):
    dds_rig, dds_analysis = _dds(lab, discovery)
    bag = tmp_path / "analysis_bag"
    analysis = procs.start("analysis", lab.analysis.argv(
        [*ROBOCHLAM, "--dds", dds_analysis, "run", "--roles", "analysis", "--quiet",
         "--record", str(bag), "--duration", str(RUN_S)]))
    rig = procs.start("rig", lab.rig.argv(
        [*ROBOCHLAM, "--dds", dds_rig, "run", "--roles", "rig", "--quiet",
         "--duration", str(RUN_S + 5)]))
    wait_for_output(rig, f"DDS {dds_rig}", timeout_s=30)
    outsider = procs.start("outsider", lab.outsider.argv(
        [sys.executable, PROBE, "/robochlam/thrust/measured", "8"]))
    assert outsider.popen.wait(timeout=60) == 0, outsider.output()
    assert "received 0" in outsider.output(), "the graph reached a third host's loopback"

    rig_pids = descendants(rig.popen.pid)
    for pid, address, port in udp_sockets_in_namespace(rig_pids):
        multicast = 224 <= int(address.split(".")[0]) <= 239
        allowed = {"127.0.0.1", lab.rig.address}
        assert address in allowed or (multicast and discovery == "interface"), (
            f"rig pid {pid} has a UDP socket on {address}:{port} ({discovery})"
        )

    assert analysis.popen.wait(timeout=RUN_S + 60) == 0, analysis.output()
    assert rig.popen.wait(timeout=60) == 0, rig.output()
    counts = _topic_counts(bag)
    for topic in ("thrust/measured", "camera/image_raw", "actuator/actuation",
                  "tail/shape/measured"):  # from the rig host
        assert counts.get(f"/robochlam/{topic}", 0) > 0, (topic, counts)
    for topic in ("thrust/predicted", "model/prediction", "comparator/residuals"):  # analysis
        assert counts.get(f"/robochlam/{topic}", 0) > 0, (topic, counts)
