"""Serialized (CDR, little endian) messages of the 1 kHz gauge stream, packed without rclpy.

Building a rosidl message in Python and serializing it costs about 12 us per message; packing
the same bytes with :mod:`struct` costs about 1 us. A publisher accepts the bytes as they are
(``publisher.publish(data)``). tests/unit/ros/test_cdr.py deserializes every packer's bytes with
rclpy and compares them with the equivalent message.
"""

from __future__ import annotations

import math
import struct

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


def _header_tail(frame_id: str) -> tuple[bytes, int]:
    """The frame_id part of a std_msgs/Header, and the padding that 8-aligns what follows."""
    name = frame_id.encode() + b"\x00"
    tail = struct.pack("<I", len(name)) + name
    end = 8 + len(tail)  # body offset after the stamp (sec, nanosec) and the frame_id
    return tail, (-end) % 8


class StampedPacker:
    """Packs messages of one type whose body is a Header (fixed frame_id) then plain fields.

    Args:
        frame_id: The header's frame.
        body_format: :mod:`struct` format of the fields after the header (little endian,
            starting 8-aligned, with the CDR padding written as ``x``).
    """

    def __init__(self, frame_id: str, body_format: str) -> None:
        tail, pad = _header_tail(frame_id)
        self._format = struct.Struct(f"<4siI{len(tail)}s{pad}x{body_format.lstrip('<')}")
        self._tail = tail

    def pack(self, t_s: float, *values: float | int | bool) -> bytes:
        """The serialized message stamped ``t_s`` [s] (finite, >= 0) with the field values.

        Raises:
            ValueError: A non-finite or negative stamp, or a non-finite float field.
        """
        if not math.isfinite(t_s) or t_s < 0:
            raise ValueError(f"stamp time must be finite and >= 0 s, got {t_s}")
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"non-finite field value {v}")
        ns = round(t_s * 1e9)
        return self._format.pack(
            _ENCAPSULATION, ns // 1_000_000_000, ns % 1_000_000_000, self._tail, *values
        )


#: geometry_msgs/WrenchStamped: force x, y, z, torque x, y, z [N, N m].
WRENCH_STAMPED = "6d"
#: robochlam_msgs/StrainGauge: voltage, zero_voltage, drift, force, uncertainty, provisional,
#: (3 bytes padding), trial.
STRAIN_GAUGE = "5d?3xI"


def thrust_wrench_packer(frame_id: str = "swimmer_body") -> StampedPacker:
    """A packer of thrust/measured: ``pack(t_s, force_x, 0.0, 0.0, 0.0, 0.0, 0.0)``."""
    return StampedPacker(frame_id, WRENCH_STAMPED)


def strain_gauge_packer(frame_id: str = "swimmer_body") -> StampedPacker:
    """A packer of strain_gauge/reading.

    ``pack(t_s, voltage, zero, drift, force, sigma, provisional, trial)``.
    """
    return StampedPacker(frame_id, STRAIN_GAUGE)
