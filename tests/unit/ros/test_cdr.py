import math

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.nodes.strain_gauge_node import reading_to_msg
from robochlam_nodes.rig.strain_gauge import GaugeReading
from robochlam_nodes.ros.cdr import strain_gauge_packer, thrust_wrench_packer
from robochlam_nodes.ros.convert import thrust_to_wrench


@pytest.mark.parametrize("t_s", [0.0, 12.3456789, 1.7e9 + 0.000123])
@pytest.mark.parametrize("frame", ["swimmer_body", "", "a", "abcdefgh"])
def test_packed_wrench_deserializes_to_the_message_thrust_to_wrench_builds(t_s, frame):
    data = thrust_wrench_packer(frame).pack(t_s, -1.5e-3, 0.0, 0.0, 0.0, 0.0, 0.0)
    got = deserialize_message(data, WrenchStamped)
    want = thrust_to_wrench(t_s, -1.5e-3)
    want.header.frame_id = frame
    assert got == want


@pytest.mark.parametrize("provisional", [True, False])
def test_packed_strain_gauge_deserializes_to_the_message_reading_to_msg_builds(provisional):
    reading = GaugeReading(5.25, 0.0123, 0.002, -1e-6, 0.0042, 3e-5, provisional, 7)
    data = strain_gauge_packer().pack(
        5.25, reading.voltage_v, reading.zero_voltage_v, reading.drift_v, reading.force_n,
        reading.uncertainty_n, reading.provisional, reading.trial,
    )
    assert deserialize_message(data, StrainGauge) == reading_to_msg(reading, 5.25)


def test_packer_refuses_non_finite_values_and_negative_stamps():
    packer = thrust_wrench_packer()
    with pytest.raises(ValueError, match="non-finite"):
        packer.pack(1.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="stamp"):
        packer.pack(-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
