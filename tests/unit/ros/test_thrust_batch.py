"""The ThrustBatch bytes: packed as rclpy serializes them, read back, checked sample by sample."""

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from robochlam_msgs.msg import ThrustBatch
from robochlam_nodes.ros.cdr import pack_thrust_batch, read_thrust_batch
from robochlam_nodes.ros.convert import seconds_to_stamp
from robochlam_nodes.ros.guard import RejectedMessage, checked_thrust_batch


def _msg(t: np.ndarray, force: np.ndarray, provisional: bool, trial: int,
         frame: str = "swimmer_body") -> ThrustBatch:
    msg = ThrustBatch(t=t.tolist(), force=force.tolist(), provisional=provisional, trial=trial)
    msg.header.stamp = seconds_to_stamp(float(t[-1]))
    msg.header.frame_id = frame
    return msg


@pytest.mark.parametrize("n", [1, 2, 20, 37])
@pytest.mark.parametrize("frame", ["swimmer_body", "", "a"])
@pytest.mark.parametrize("provisional", [True, False])
def test_packed_batch_is_the_message_rclpy_serializes(n, frame, provisional):
    t = 1.8e9 + np.arange(n) * 1e-3 + 1.25e-4
    force = np.sin(np.arange(n)) * 1e-3
    raw = pack_thrust_batch(t, force, provisional, 7, frame)
    # rclpy's layout (its padding bytes are not zeroed, so the lengths and values compare)
    assert len(raw) == len(serialize_message(_msg(t, force, provisional, 7, frame)))
    back = deserialize_message(raw, ThrustBatch)
    assert back.t.tolist() == t.tolist() and back.force.tolist() == force.tolist()
    assert back.header.frame_id == frame and back.provisional is provisional


def test_reader_reads_what_rclpy_serializes_and_refuses_damaged_bytes():
    t = 5.0 + np.arange(3) * 1e-3
    force = np.array([1e-3, -2e-3, 3e-3])
    raw = serialize_message(_msg(t, force, False, 2 ** 32 - 1, "swimmer_body"))
    sec, nanosec, frame, tt, ff, provisional, trial = read_thrust_batch(raw)
    assert (sec, frame, provisional, trial) == (5, "swimmer_body", False, 2 ** 32 - 1)
    assert nanosec == 2_000_000
    assert tt.tolist() == t.tolist() and ff.tolist() == force.tolist()
    with pytest.raises(ValueError, match="cut short"):
        read_thrust_batch(raw[:-6])
    with pytest.raises(ValueError, match="trailing data"):
        read_thrust_batch(raw + b"\xa5" * 8)
    with pytest.raises(ValueError, match="little-endian"):
        read_thrust_batch(b"\x01\x00" + raw[2:])
    ragged = serialize_message(ThrustBatch(t=[1.0, 2.0], force=[1e-3]))
    with pytest.raises(ValueError, match="2 stamps for 1 forces"):
        read_thrust_batch(ragged)


def test_packer_refuses_empty_ragged_and_non_finite_batches():
    t = np.array([1.0, 1.001])
    with pytest.raises(ValueError, match="at least one"):
        pack_thrust_batch(np.array([]), np.array([]), True, 0)
    with pytest.raises(ValueError, match="as many stamps as forces"):
        pack_thrust_batch(t, np.array([1e-3]), True, 0)
    with pytest.raises(ValueError, match="stamps"):
        pack_thrust_batch(np.array([-1.0, 1.0]), np.zeros(2), True, 0)
    with pytest.raises(ValueError, match="non-finite force"):
        pack_thrust_batch(t, np.array([math.nan, 0.0]), True, 0)


def test_checked_batch_keeps_the_physical_samples_and_counts_the_others():
    t = 100.0 + np.arange(5) * 1e-3
    force = np.array([1e-3, math.nan, 2e-3, 50.0, 3e-3])
    t[4] = 1e6  # far ahead of the clock at 100 s
    raw = serialize_message(_msg(t, force, True, 3))
    samples = checked_thrust_batch(raw, now_s=100.0, bound_n=10.0, frames=("swimmer_body",))
    assert samples.t_s.tolist() == [t[0], t[2]]
    assert samples.force_n.tolist() == [1e-3, 2e-3]
    assert samples.rejected == 3
    assert samples.reason == "thrust is not finite"
    assert (samples.provisional, samples.trial) == (True, 3)
    clean = checked_thrust_batch(pack_thrust_batch(t[:3:2], force[:3:2], False, 1), 100.0)
    assert clean.rejected == 0 and clean.reason is None


def test_checked_batch_rejects_undecodable_bytes_and_a_wrong_frame():
    raw = pack_thrust_batch(np.array([1.0]), np.array([1e-3]), True, 0, "camera")
    with pytest.raises(RejectedMessage, match="frame 'swimmer_body'"):
        checked_thrust_batch(raw, 0.0, frames=("swimmer_body", ""))
    with pytest.raises(RejectedMessage, match="undecodable ThrustBatch"):
        checked_thrust_batch(raw[:20], 0.0)
