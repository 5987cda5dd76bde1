"""`robochlam record` as a process, SIGKILLed after a live stream went quiet: the recorder's flush
timer has put every acknowledged message on disk, and `robochlam repair` gives them all back.
"""

import signal
import sys
import time

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.duration import Duration
from rclpy.qos import QoSProfile

from robochlam_nodes.bags.reader import BagReader
from robochlam_nodes.bags.storage import scan_mcap
from robochlam_nodes.cli.main import main

ROBOCHLAM = [sys.executable, "-m", "robochlam_nodes.cli.main"]
THRUST = "/robochlam/thrust/measured"
SENT = 300


@pytest.mark.graph
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkilled_recorder_keeps_every_acknowledged_message_after_repair(
    ros, procs, tmp_path, storage, capsys
):
    bag = tmp_path / "bag"
    recorder = procs.start("record", [*ROBOCHLAM, "record", str(bag), "--topics",
                                      "thrust/measured", "--storage", storage])
    src = ros.node("live_source")
    thrust = src.create_publisher(WrenchStamped, THRUST, QoSProfile(depth=1000))
    ros.wait_for_subscribers(thrust, timeout_s=60)
    for k in range(SENT):
        msg = WrenchStamped()
        msg.header.stamp.sec = 1000
        msg.header.stamp.nanosec = k * 1_000_000
        msg.wrench.force.x = float(k)
        thrust.publish(msg)
        ros.executor.spin_once(timeout_sec=0.001)
    assert thrust.wait_for_all_acked(Duration(seconds=20))
    # The stream is quiet now: only the recorder's timer can make the last messages durable.
    unfinished = bag / "bag_0" / ("bag_0.mcap" if storage == "mcap" else "bag_0.db3")
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        if storage == "mcap" and unfinished.is_file():
            if scan_mcap(unfinished).message_count >= SENT:
                break
        elif storage == "sqlite3" and unfinished.is_file():
            import sqlite3

            with sqlite3.connect(f"file:{unfinished}?mode=ro", uri=True) as conn:
                try:
                    if conn.execute("SELECT count(*) FROM messages").fetchone()[0] >= SENT:
                        break
                except sqlite3.OperationalError:
                    pass
        time.sleep(0.05)
    recorder.popen.send_signal(signal.SIGKILL)
    recorder.popen.wait(timeout=30)
    recorder.stop()
    assert main(["repair", str(bag)]) == 0
    assert f"recovered {SENT} messages on 1 topics" in capsys.readouterr().out
    with BagReader(bag.with_name(bag.name + ".repaired")) as reader:
        forces = [m.msg.wrench.force.x for m in reader.messages([THRUST])]
    assert forces == [float(k) for k in range(SENT)]
