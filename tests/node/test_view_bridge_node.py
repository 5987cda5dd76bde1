"""The view bridge node in one process: on-demand subscriptions, malformed input, markers."""

import json

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker
from websockets.sync.client import connect

from robochlam_msgs.msg import Residuals
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.nodes.view_bridge_node import ViewBridgeNode
from robochlam_nodes.ros.qos import SENSOR, STATE

THRUST = "/robochlam/thrust/measured"
RESIDUALS = "/robochlam/comparator/residuals"


def _view(ros, **params):
    overrides = [Parameter("view_port", value=0), Parameter("web_port", value=0),
                 *(Parameter(k, value=v) for k, v in params.items())]
    return ros.add(ViewBridgeNode(context=ros.context, parameter_overrides=overrides))


def test_thrust_is_taken_from_dds_only_while_a_page_is_open(ros):
    view = _view(ros, scan_period_s=0.1)
    pub = ros.node("thrust_source").create_publisher(WrenchStamped, THRUST, SENSOR)
    ros.spin_until(lambda: THRUST in view._topic_types, 10, "the thrust topic discovered")
    ros.spin_for(0.5)
    assert THRUST not in view.subscribed_topics
    with connect(f"ws://127.0.0.1:{view.web.port}/ws", open_timeout=10):
        ros.spin_until(lambda: THRUST in view.subscribed_topics, 10, "thrust subscribed")
        msg = WrenchStamped()
        msg.header.frame_id = "swimmer_body"
        for k in range(40):
            msg.header.stamp.sec, msg.header.stamp.nanosec = 100, k * 5_000_000
            msg.wrench.force.x = 1e-3 * k
            pub.publish(msg)
            ros.spin_for(0.01)
        ros.spin_until(lambda: len(view.state.measured) >= 10, 10, "thrust points in the state")
    ros.spin_until(lambda: THRUST not in view.subscribed_topics, 10, "thrust unsubscribed")


def test_a_malformed_message_is_counted_and_the_bridge_goes_on(ros):
    view = _view(ros, scan_period_s=0.1)
    probe = ros.node("residuals_source")
    pub = probe.create_publisher(Residuals, RESIDUALS, STATE)
    diagnostics = ros.collect(DiagnosticArray, "/diagnostics")
    ros.spin_until(lambda: RESIDUALS in view.subscribed_topics, 10, "residuals subscribed")
    pub.publish(b"\x00\x01\x00\x00\x07")  # a CDR header and one stray byte
    good = Residuals(measured_mean_force=1e-3, cycles=2, settled=True)
    ros.spin_until(lambda: view.diagnostics.rejected_on(RESIDUALS) >= 1, 10,
                   "the malformed message counted")
    pub.publish(good)
    ros.spin_until(lambda: view.state.snapshot()["residuals"] is not None, 10,
                   "the next good message used")

    def counted() -> bool:
        return any(kv.key.startswith("rejected/robochlam/comparator/residuals/")
                   and int(kv.value) >= 1
                   for array in diagnostics for s in array.status if "view" in s.name
                   for kv in s.values)

    ros.spin_until(counted, 10, "the rejection counted on /diagnostics")


def test_shapes_become_markers_while_someone_subscribes(ros):
    view = _view(ros, scan_period_s=0.1)
    probe = ros.node("shape_source")
    pub = probe.create_publisher(TailShapeMsg, "/robochlam/tail/shape/predicted", STATE)
    markers = ros.collect(Marker, "/robochlam/tail/markers", STATE)
    ros.spin_until(lambda: "/robochlam/tail/shape/predicted" in view.subscribed_topics, 10,
                   "shapes subscribed for the markers")
    s = np.linspace(0.0, 0.2, 9)
    shape = TailShapeMsg(valid=True, length=0.2, s=s.tolist(), x=s.tolist(), y=(0.01 * s).tolist())
    shape.header.frame_id = "tail_base"
    for _ in range(3):
        pub.publish(shape)
        ros.spin_for(0.05)
    ros.spin_until(lambda: len(markers) >= 1, 10, "a marker")
    assert markers[0].type == Marker.LINE_STRIP and markers[0].ns == "predicted"
    assert [p.y for p in markers[0].points] == pytest.approx((0.01 * s).tolist())


def test_the_trackers_bytes_with_padding_after_the_last_field_are_no_malformed_message(ros):
    from robochlam_nodes.bags.messages import deserialize, serialize
    from robochlam_nodes.records import TailShape
    from robochlam_nodes.ros.convert import shape_to_bytes

    measured = "/robochlam/tail/shape/measured"
    view = _view(ros, scan_period_s=0.1)
    pub = ros.node("tracker_source").create_publisher(TailShapeMsg, measured, STATE)
    markers = ros.collect(Marker, "/robochlam/tail/markers", STATE)
    ros.spin_until(lambda: measured in view.subscribed_topics, 10, "measured shapes subscribed")
    # An invalid shape as the tracker publishes it: empty s, x, y leave bytes after the last
    # field (rclpy's layout, 8 or 12 bytes by the reason's length), made non-zero as rclpy
    # leaves them.
    invalid = shape_to_bytes(TailShape(t_s=5.0, s_m=np.zeros(0), x_m=np.zeros(0),
                                       y_m=np.zeros(0), valid=False, reason="tail out of frame"))
    end = len(serialize(deserialize(invalid, "robochlam_msgs/msg/TailShape")))
    assert len(invalid) - end > 3  # more than rosbags' own decoder accepts
    invalid = invalid[:end] + b"\xa5" * (len(invalid) - end)
    s = np.linspace(0.0, 0.2, 9)
    valid = shape_to_bytes(TailShape(t_s=5.1, s_m=s, x_m=s, y_m=0.01 * s))
    for _ in range(3):
        pub.publish(invalid)
        pub.publish(valid)
        ros.spin_for(0.05)
    ros.spin_until(lambda: view.counts.get(measured, 0) >= 2 and markers, 10,
                   "both shapes taken and a marker drawn")
    assert view.diagnostics.rejected_on(measured) == 0
    pub.publish(valid + b"\x00" * 8)  # trailing data: refused with its reason
    ros.spin_until(lambda: view.diagnostics.rejected_on(measured) == 1, 10,
                   "the shape with trailing data counted")
    assert "8 bytes of trailing data" in view.diagnostics.message("input")


def test_a_bad_parameter_is_refused_with_its_reason(ros):
    with pytest.raises(Exception, match="jpeg_quality"):
        _view(ros, jpeg_quality=0)
    view = _view(ros)
    result = view.set_parameters([Parameter("compressed_rate_hz", value=-1.0)])[0]
    assert not result.successful
    assert view.params.value.compressed_rate_hz == 15.0


def test_a_control_without_its_service_says_so(ros):
    view = _view(ros)
    with pytest.raises(Exception, match="not in the graph"):
        view.call_control("start", {})
    with pytest.raises(ValueError, match="unknown control"):
        view.call_control("format_disk", {})
    assert json.loads(json.dumps(view.state.snapshot()))["services"] == []
