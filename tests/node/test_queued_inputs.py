"""QueuedInputs: messages wait in their queues until taken, then reach handlers in arrival order."""

from __future__ import annotations

import struct

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import Int32

from robochlam_nodes.nodes.estimator_node import EstimatorNode
from robochlam_nodes.ros.convert import seconds_to_stamp
from robochlam_nodes.ros.qos import SENSOR_DEEP, STATE
from robochlam_nodes.ros.queued import QueuedInputs, decoded


def test_messages_wait_until_taken_and_reach_handlers_in_arrival_order(ros):
    owner = ros.node("owner")
    inputs = QueuedInputs(owner)
    seen: list[tuple[str, int]] = []
    inputs.subscribe(Int32, "/queued/a", decoded(Int32, lambda m: seen.append(("a", m.data))),
                     STATE)
    def on_b(raw: bytes) -> None:  # raw: the serialized Int32
        seen.append(("b", struct.unpack_from("<i", raw, 4)[0]))

    inputs.subscribe(Int32, "/queued/b", on_b, STATE)
    try:
        sender = ros.node("sender")
        pub_a = sender.create_publisher(Int32, "/queued/a", STATE)
        pub_b = sender.create_publisher(Int32, "/queued/b", STATE)
        ros.wait_for_subscribers(pub_a)
        ros.wait_for_subscribers(pub_b)
        order = [("a", 0), ("b", 1), ("b", 2), ("a", 3), ("b", 4), ("a", 5)]
        for name, k in order:
            (pub_a if name == "a" else pub_b).publish(Int32(data=k))
            ros.spin_for(0.02)  # distinct reception times
        ros.spin_for(0.3)
        assert seen == []  # no executor spins the queued subscriptions
        assert inputs.take() == len(order)
        numbers = [k for _, k in seen]
        assert numbers == [k for _, k in order]
        assert [name for name, _ in seen] == [name for name, _ in order]
        assert inputs.take() == 0
    finally:
        inputs.destroy()


def test_estimator_counts_undecodable_and_unphysical_thrust_without_crashing(ros):
    node = ros.add(EstimatorNode(context=ros.context))
    counters: dict[str, str] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith("robochlam/estimator"):
                counters.update({kv.key: kv.value for kv in status.values})

    ros.node("diag").create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    pub = ros.node("gauge").create_publisher(WrenchStamped, "/robochlam/thrust/measured",
                                             SENSOR_DEEP)
    ros.wait_for_subscribers(pub)
    good = WrenchStamped()
    good.header.frame_id = "swimmer_body"
    good.header.stamp = seconds_to_stamp(1.0)
    good.wrench.force.x = 1e-3
    wrong_frame = WrenchStamped()
    wrong_frame.header.frame_id = "camera"
    huge = WrenchStamped()
    huge.header.frame_id = "swimmer_body"
    huge.wrench.force.x = 1e9
    for msg in (good, wrong_frame, huge):
        pub.publish(msg)
    pub.publish(b"\x00\x01\x00\x00" + struct.pack("<i", 5))  # cut short
    # No batch publisher: the per-sample stream is taken (ros.thrust_input.MeasuredThrust).
    ros.spin_until(
        lambda: node.measured.messages["per_sample"] == 4
        and node.received["thrust_measured"] == 1
        and sum(int(v) for k, v in counters.items()
                if k.startswith("rejected/thrust/measured/")) == 3
        and counters.get("rejected/thrust/measured/wrong_frame") == "1"
        and counters.get("rejected/thrust/measured/thrust_beyond_bound") == "1"
        and counters.get("rejected/thrust/measured/undecodable") == "1",
        timeout_s=20,
        what="4 thrust messages taken, 3 counted as malformed",
    )
