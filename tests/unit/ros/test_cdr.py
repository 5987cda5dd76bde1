import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from robochlam_msgs.msg import Actuation, StrainGauge
from robochlam_msgs.msg import TailShape as TailShapeMsg
from robochlam_nodes.nodes.actuator_node import sample_to_msgs
from robochlam_nodes.nodes.strain_gauge_node import reading_to_msg
from robochlam_nodes.records import TailShape
from robochlam_nodes.rig.actuation import (
    ActuationConfig,
    ActuationGenerator,
    ActuationLimits,
    ActuationState,
)
from robochlam_nodes.rig.strain_gauge import GaugeReading
from robochlam_nodes.ros.cdr import (
    ACTUATION_READER,
    HEADER_READER,
    JOINT_STATE_READER,
    STRAIN_GAUGE_READER,
    WRENCH_STAMPED_READER,
    JointStatePacker,
    actuation_packer,
    pack_tail_shape,
    strain_gauge_packer,
    thrust_wrench_packer,
)
from robochlam_nodes.ros.convert import (
    seconds_to_stamp,
    shape_to_bytes,
    shape_to_msg,
    thrust_to_wrench,
)

FRAMES = ["", "a", "abc", "swimmer_body", "seven77", "eight888", "a_frame_id_of_thirty_one_chars"]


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
    with pytest.raises(ValueError, match="non-finite"):
        strain_gauge_packer().pack(1.0, 0.0, 0.0, 0.0, -math.inf, 0.0, True, 2**40)
    with pytest.raises(ValueError, match="stamp"):
        packer.pack(-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    joints = JointStatePacker("tail_base")
    for position, velocity in ((math.nan, 0.0), (0.0, math.inf)):
        with pytest.raises(ValueError, match="non-finite"):
            joints.pack(1.0, position, velocity)
    with pytest.raises(ValueError, match="stamp"):
        joints.pack(math.nan, 0.0, 0.0)


def _samples(exact_yoke: bool, n_harmonics: int) -> list:
    """Actuation samples through a ramp, a run and a stop (every state, wrapped phases)."""
    generator = ActuationGenerator(ActuationConfig(0.435, 1.31, 0.5, 2.0), ActuationLimits(),
                                   exact_yoke=exact_yoke, n_harmonics=n_harmonics)
    samples = [generator.sample(0.0)]
    generator.start(1.0)
    samples += [generator.sample(1.0 + 0.37 * k) for k in range(30)]
    generator.stop(12.5)
    samples += [generator.sample(12.5 + 0.5 * k) for k in range(6)]
    assert {s.state for s in samples} == set(ActuationState)
    return samples


@pytest.mark.parametrize("exact_yoke, n_harmonics", [(False, 5), (True, 5), (True, 1)])
def test_packed_actuation_and_joint_state_deserialize_to_the_messages_sample_to_msgs_builds(
    exact_yoke, n_harmonics
):
    joints, actuations = JointStatePacker("tail_base"), actuation_packer(n_harmonics)
    for sample in _samples(exact_yoke, n_harmonics):
        t = sample.t_s + 1.7e9
        joint, actuation = sample_to_msgs(sample, seconds_to_stamp(t))
        h = sample.harmonic_amplitudes_rad
        packed = actuations.pack(
            t, sample.amplitude_rad, sample.effective_amplitude_rad,
            sample.angular_frequency_rad_s, sample.phase_rad, sample.base_angle_rad,
            sample.base_rate_rad_s, int(sample.state), sample.cycle, len(h), *h,
        )
        assert deserialize_message(packed, Actuation) == actuation
        assert len(packed) == len(serialize_message(actuation))
        packed = joints.pack(t, sample.base_angle_rad, sample.base_rate_rad_s)
        assert deserialize_message(packed, JointState) == joint
        assert len(packed) == len(serialize_message(joint))


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("joint", ["", "j", "abc", "tail_base", "a_joint_named_at_length"])
def test_packed_joint_state_is_the_message_rclpy_serializes_for_any_names(frame, joint):
    msg = JointState(name=[joint], position=[-0.25], velocity=[3.5])
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = 7, 250_000_000
    packed = JointStatePacker(joint, frame).pack(7.25, -0.25, 3.5)
    assert deserialize_message(packed, JointState) == msg
    assert len(packed) == len(serialize_message(msg))


@pytest.mark.parametrize("frame", FRAMES)
def test_packed_actuation_is_the_message_rclpy_serializes_for_any_frame(frame):
    msg = Actuation(amplitude=0.4, effective_amplitude=0.3, angular_frequency=1.31, phase=6.2,
                    base_angle=-0.1, base_angular_rate=0.2, state=3, cycle=2**32 - 1,
                    harmonic_amplitudes=[0.3, 0.0, 0.01])
    msg.header.frame_id = frame
    msg.header.stamp.sec = 4
    packed = actuation_packer(3, frame).pack(4.0, 0.4, 0.3, 1.31, 6.2, -0.1, 0.2, 3, 2**32 - 1,
                                             3, 0.3, 0.0, 0.01)
    assert deserialize_message(packed, Actuation) == msg
    assert len(packed) == len(serialize_message(msg))
    with pytest.raises(ValueError, match="n_harmonics"):
        actuation_packer(0)


def _wrench_msg(sec: int, nanosec: int, frame: str, force: tuple[float, ...]) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = frame
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = force
    return msg


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("sec, nanosec", [(0, 0), (1_700_000_000, 999_999_999), (-1, 5)])
def test_wrench_reader_reads_what_rclpy_serializes(frame, sec, nanosec):
    force = (-1.5e-3, 2.0, -3.25, 4e-9, 5.5, -6e300)
    raw = serialize_message(_wrench_msg(sec, nanosec, frame, force))
    assert WRENCH_STAMPED_READER.unpack(raw) == (sec, nanosec, force)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("provisional", [True, False])
def test_strain_gauge_reader_reads_what_rclpy_serializes(frame, provisional):
    reading = GaugeReading(5.25, 0.0123, 0.002, -1e-6, 0.0042, 3e-5, provisional, 7)
    msg = reading_to_msg(reading, 12.5)
    msg.header.frame_id = frame
    raw = serialize_message(msg)
    sec, nanosec, fields = STRAIN_GAUGE_READER.unpack(raw)
    assert (sec, nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    assert fields == (0.0123, 0.002, -1e-6, 0.0042, 3e-5, provisional, 7)


@pytest.mark.parametrize("frame", ["swimmer_body", "", "abcdefgh"])
def test_readers_read_back_what_the_packers_write(frame):
    raw = thrust_wrench_packer(frame).pack(3.5, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert WRENCH_STAMPED_READER.unpack(raw) == (3, 500_000_000, (1e-3, 0.0, 0.0, 0.0, 0.0, 0.0))
    raw = strain_gauge_packer(frame).pack(2.0, 1.0, 0.5, 0.0, 1e-3, 1e-5, True, 4)
    assert STRAIN_GAUGE_READER.unpack(raw) == (2, 0, (1.0, 0.5, 0.0, 1e-3, 1e-5, True, 4))


def test_readers_refuse_short_big_endian_and_garbage_bytes(rng):
    wrench = serialize_message(_wrench_msg(5, 6, "swimmer_body", (1.0,) * 6))
    gauge = serialize_message(StrainGauge())
    for reader, raw in ((WRENCH_STAMPED_READER, wrench), (STRAIN_GAUGE_READER, gauge)):
        assert all(reader.unpack(raw[:n]) is None for n in range(len(raw)))  # every truncation
        assert reader.unpack(b"\x00\x00" + raw[2:]) is None  # big-endian encapsulation
        assert reader.unpack(b"\x00\x07" + raw[2:]) is None  # XCDR2
        overrun = bytearray(raw)
        overrun[12:16] = (len(raw)).to_bytes(4, "little")  # frame_id running past the end
        assert reader.unpack(bytes(overrun)) is None
        assert reader.unpack(b"") is None
        for _ in range(50):  # garbage of the message's length, also after a plausible header
            assert reader.unpack(rng.bytes(len(raw))) is None
            assert reader.unpack(b"\x00\x01\x00\x00" + rng.bytes(len(raw) - 4)) is None


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("harmonics", [[], [0.4], [0.4, 0.01, 1e-4, 1e-6]])
def test_actuation_reader_reads_every_field_rclpy_serializes_and_its_packer_writes(
        frame, harmonics):
    msg = Actuation(amplitude=0.4, effective_amplitude=0.3, angular_frequency=1.31, phase=2.5,
                    base_angle=-0.1, base_angular_rate=0.2, state=Actuation.STATE_RAMPING,
                    cycle=12, harmonic_amplitudes=harmonics)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000, 500_000_000
    msg.header.frame_id = frame
    raw = serialize_message(msg)
    fields = ACTUATION_READER.read(raw)
    assert fields == (1_700_000_000, 500_000_000, 0.4, 0.3, 1.31, 2.5, -0.1, 0.2, 1, 12,
                      tuple(harmonics))
    assert isinstance(fields.state, int) and fields.harmonic_amplitudes == tuple(harmonics)
    exact = raw[: 4 + ((12 + len(frame) + 1 + 7) & ~7) + 60 + (4 + 8 * len(harmonics)
                                                                 if harmonics else 0)]
    assert ACTUATION_READER.read(exact) == fields  # as DDS sends it: no size-estimate padding
    if harmonics:
        packed = actuation_packer(len(harmonics), frame).pack(
            1_700_000_000.5, 0.4, 0.3, 1.31, 2.5, -0.1, 0.2, 1, 12, len(harmonics),
            *harmonics)
        assert ACTUATION_READER.read(packed) == fields
    for n in range(len(exact)):  # every truncation is refused
        with pytest.raises(ValueError):
            ACTUATION_READER.read(exact[:n])


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("names", [[], ["tail_base"], ["a", "bc", "def", "ghij", ""]])
@pytest.mark.parametrize("positions", [[], [0.435], [-1.25, 2.0, 3.0]])
def test_joint_state_reader_reads_the_stamp_and_first_position_rclpy_serializes(
        frame, names, positions):
    velocities = [0.5 - i for i in range(len(positions))]
    msg = JointState(name=names, position=positions, velocity=velocities, effort=[1.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_123, 456_789
    msg.header.frame_id = frame
    raw = serialize_message(msg)
    expected = (positions[0], 0.5) if positions else (None, None)
    assert JOINT_STATE_READER.read(raw) == (1_700_000_123, 456_789, expected)
    for n in range(len(raw) - 1):  # a cut message is refused, or read as far as it goes
        try:
            sec, _, fields = JOINT_STATE_READER.read(raw[:n])
        except ValueError:
            continue
        assert sec == 1_700_000_123 and fields == expected


@pytest.mark.parametrize("frame", FRAMES)
def test_header_reader_reads_the_stamp_of_every_stamped_message_rclpy_serializes(frame):
    shape = TailShapeMsg(s=[0.0, 0.1], x=[0.0, 0.1], y=[0.0, 0.0], length=0.2, valid=True)
    for msg in (shape, JointState(name=["j"], position=[1.0]), StrainGauge(),
                _wrench_msg(0, 0, frame, (0.0,) * 6)):
        msg.header.stamp.sec, msg.header.stamp.nanosec = 42, 7
        msg.header.frame_id = frame
        assert HEADER_READER.read(serialize_message(msg)) == (42, 7, ())


def test_header_readers_refuse_short_big_endian_and_overrunning_bytes(rng):
    raw = serialize_message(JointState(name=["tail_base"], position=[1.0], velocity=[2.0]))
    assert JOINT_STATE_READER.read(raw)[2] == (1.0, 2.0)
    assert JOINT_STATE_READER.read(serialize_message(JointState(velocity=[3.0])))[2] == (None, 3.0)
    for reader in (HEADER_READER, JOINT_STATE_READER):
        for bad in (b"", raw[:15], b"\x00\x00" + raw[2:], b"\x00\x07" + raw[2:]):
            with pytest.raises(ValueError):
                reader.read(bad)
        overrun = bytearray(raw)
        overrun[12:16] = (len(raw)).to_bytes(4, "little")  # frame_id running past the end
        with pytest.raises(ValueError):
            reader.read(bytes(overrun))
    huge = bytearray(raw)
    huge[20:24] = (2**31).to_bytes(4, "little")  # more names than the bytes can hold
    with pytest.raises(ValueError, match="joints"):
        JOINT_STATE_READER.read(bytes(huge))
    for _ in range(200):  # garbage after a plausible header: a ValueError or a reading, no other
        try:
            JOINT_STATE_READER.read(b"\x00\x01\x00\x00" + rng.bytes(len(raw) - 4))
        except ValueError:
            pass


@pytest.mark.parametrize("n", [0, 1, 7, 101])
@pytest.mark.parametrize(("source", "reason", "valid"), [
    ("camera", "", True), ("camera", "time budget exceeded", False), ("nonlinear", "x", True),
    ("", "ab", False), ("linear-fd", "abcdefg", True),
])
def test_packed_tail_shape_deserializes_to_the_message_shape_to_msg_builds(n, source, reason,
                                                                             valid):
    rng = np.random.default_rng(n)
    shape = TailShape(t_s=1.7e9 + 0.0123456789, s_m=np.linspace(0.0, 0.03, n),
                      x_m=rng.normal(size=n), y_m=rng.normal(size=n), valid=valid,
                      confidence=0.625, reason=reason, source=source, length_m=0.03)
    raw = shape_to_bytes(shape)
    assert deserialize_message(raw, TailShapeMsg) == shape_to_msg(shape)
    # rclpy leaves CDR padding unwritten (its bytes vary there): compare the layout's size.
    assert len(raw) == len(serialize_message(shape_to_msg(shape)))


def test_tail_shape_packer_refuses_a_bad_stamp_length_or_ragged_arrays():
    s = np.linspace(0.0, 0.03, 5)
    with pytest.raises(ValueError, match="stamp"):
        pack_tail_shape(-1.0, "camera", 0.03, True, 1.0, "", s, s, s)
    with pytest.raises(ValueError, match="length"):
        pack_tail_shape(1.0, "camera", math.nan, True, 1.0, "", s, s, s)
    with pytest.raises(ValueError, match="differ"):
        pack_tail_shape(1.0, "camera", 0.03, True, 1.0, "", s, s, s[:4])


def test_readers_refuse_trailing_data_and_say_why():
    from robochlam_nodes.ros.guard import RejectedMessage, checked_serialized_thrust

    raw = serialize_message(_wrench_msg(5, 6, "swimmer_body", (1e-3,) * 6))  # ends 8-aligned
    assert WRENCH_STAMPED_READER.unpack(raw + b"\x00" * 4) is None
    with pytest.raises(ValueError, match=r"ends at byte 84 but the message has 92 bytes: "
                                         r"8 bytes of trailing data"):
        WRENCH_STAMPED_READER.read(raw + b"\xa5" * 8, "WrenchStamped")
    with pytest.raises(RejectedMessage, match=r"undecodable WrenchStamped: .*4 bytes of trailing"):
        checked_serialized_thrust(raw + b"\x00" * 4, 0.0)
    with pytest.raises(RejectedMessage, match=r"undecodable WrenchStamped: .*cut short"):
        checked_serialized_thrust(raw[:-8], 0.0)
    assert checked_serialized_thrust(raw, 0.0) == (5 + 6e-9, 1e-3)


@pytest.mark.parametrize("shape", [(480, 720), (5, 7, 3), (1, 1)])
@pytest.mark.parametrize("frame_id", ["camera", "", "cam_x7"])
def test_packed_image_deserializes_to_the_frame_and_reads_back_from_rclpy_bytes(shape, frame_id):
    from sensor_msgs.msg import Image

    from robochlam_nodes.ros.cdr import pack_image, read_image
    from robochlam_nodes.vision.images import frame_from_image

    frame = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    raw = pack_image(frame, (1766650000, 123456789), frame_id)
    msg = deserialize_message(raw, Image)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1766650000, 123456789)
    assert msg.header.frame_id == frame_id
    assert (msg.height, msg.width, msg.step) == (shape[0], shape[1], frame[0].size)
    assert msg.encoding == ("mono8" if frame.ndim == 2 else "bgr8") and not msg.is_bigendian
    assert np.array_equal(frame_from_image(msg), frame)
    # rclpy's bytes of the same message: every field read in place, the pixels a view.
    fields = read_image(serialize_message(msg))
    assert (fields.sec, fields.nanosec, fields.frame_id) == (1766650000, 123456789, frame_id)
    assert (fields.height, fields.width, fields.step, fields.encoding) == (
        msg.height, msg.width, msg.step, msg.encoding)
    assert np.array_equal(frame_from_image(fields), frame)
    assert pack_image(frame, 12.5, frame_id)[4:12] == bytes.fromhex("0c0000000065cd1d")


def test_image_packer_and_reader_refuse_bad_frames_and_cut_or_padded_bytes():
    from robochlam_nodes.ros.cdr import pack_image, read_image

    for bad in (np.zeros((4, 4), np.uint16), np.zeros((4, 4, 2), np.uint8), np.zeros(4, np.uint8)):
        with pytest.raises(ValueError, match="uint8 HxW or HxWx3"):
            pack_image(bad, 1.0)
    with pytest.raises(ValueError, match="stamp"):
        pack_image(np.zeros((2, 2), np.uint8), -1.0)
    raw = pack_image(np.zeros((5, 7), np.uint8), 1.0)  # 35 pixel bytes: not 4-aligned
    for cut in (3, 17, 30, 47, len(raw) - 1):
        with pytest.raises(ValueError):
            read_image(raw[:cut])
    with pytest.raises(ValueError, match="trailing data"):
        read_image(raw + bytes(8))
    padding = (-len(raw)) % 4
    assert padding and read_image(raw + bytes(padding)).height == 5  # a writer's padding
