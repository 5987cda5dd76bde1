"""`robochlam view` beside a replayed bag: the same bridge and page, on the bag's own times."""

import json
import time

import pytest
from foxglove_client import FoxgloveClient
from view_harness import ROBOCHLAM, view_ports
from websockets.sync.client import connect

from robochlam_nodes.bags.reader import BagReader

BAG = "bags/virtual_rig_calL3.11"


@pytest.mark.graph
@pytest.mark.timeout(180)
def test_view_beside_a_replay_serves_the_bags_topics_and_thrust_on_its_stamps(procs):
    with BagReader(BAG) as reader:
        start_s, end_s = reader.start_ns * 1e-9, reader.end_ns * 1e-9
    view = procs.start("view", [*ROBOCHLAM, "view", "--view-port", "0", "--web-port", "0"])
    foxglove_port, web_port = view_ports(view)
    replay = procs.start("replay", [*ROBOCHLAM, "replay", BAG, "--loop"])
    with FoxgloveClient(f"ws://127.0.0.1:{foxglove_port}") as client:
        client.wait_for_channels(["/robochlam/thrust/measured", "/robochlam/actuator/actuation",
                                  "/robochlam/tail/shape/measured"], 60)
    samples: list[float] = []
    with connect(f"ws://127.0.0.1:{web_port}/ws", open_timeout=10) as page:
        deadline = time.monotonic() + 60
        while len(samples) < 200:
            assert time.monotonic() < deadline, f"{len(samples)} thrust points from the replay"
            msg = page.recv(timeout=deadline - time.monotonic())
            if isinstance(msg, str) and json.loads(msg)["type"] == "update":
                update = json.loads(msg)
                samples += update["measured"]["t"]
    assert update["actuation"]["state"] in ("ramping", "running")
    # the page's time axis is the bag's header stamps, not the wall clock of the replay
    assert all(start_s - 1.0 <= t <= end_s + 1.0 for t in samples)
    assert replay.stop() == 0, replay.output()[-2000:]
    assert view.stop() == 0, view.output()[-2000:]
