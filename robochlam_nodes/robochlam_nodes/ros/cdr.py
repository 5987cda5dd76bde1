"""Serialized (CDR, little endian) messages of the 1 kHz streams, packed and read without rclpy.

Building a rosidl message in Python and serializing it costs about 12 us per message; packing
the same bytes with :mod:`struct` costs about 1 us. A publisher accepts the bytes as they are
(``publisher.publish(data)``). Reading is the same in reverse: :class:`StampedUnpacker` takes the
stamp and the fields of a raw message (``raw=True`` subscription, a bag) in place, several times
faster than ``deserialize_message``. tests/unit/ros/test_cdr.py deserializes every packer's
bytes with rclpy and compares them with the equivalent message, and reads rclpy's own bytes back.

This module imports no rclpy: the offline analysis reads bags with it.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
#: After the encapsulation: the header's stamp (sec, nanosec) and its frame_id's length.
_STAMP_AND_FRAME_LENGTH = struct.Struct("<iII")


class CdrLengthError(ValueError):
    """Serialized bytes that go on after their message's last field further than any padding."""


def _round4(n: int) -> int:
    return (n + 3) & ~3


def check_cdr_end(
    length: int, end: int, type_name: str, estimate: Callable[[], int | None] | None = None
) -> None:
    """Accept the bytes after a message's last field where, and only where, a ROS 2 writer pads.

    Two writers on these hosts leave bytes after the last field, whatever their content:

    - Fast DDS sends a payload rounded up to a multiple of 4 bytes (seen on every topic the
      graph publishes as messages: /diagnostics, camera_info, residuals; 1 to 3 bytes, the
      encapsulation's options left 0).
    - rclpy's ``serialize_message`` (rmw_fastrtps ``rmw_serialize``) gives a buffer as long as
      Fast CDR's size estimate (the typesupport's ``get_serialized_size``), which counts the
      alignment of the elements of an empty sequence of 8-byte values that the serializer never
      writes (4 bytes each, not zeroed): JointState with one joint and no effort is 76 bytes
      for a 72-byte message. Bags of such bytes (a packer copying that layout, a recorder of
      a publisher that sends them) hold the same.

    Everything else after the last field is data this message definition does not have.

    Args:
        length: Size of the serialized message [bytes], the 4-byte encapsulation included.
        end: Where its last field ends [bytes from the start of the buffer].
        type_name: The message type, for the error.
        estimate: Where Fast CDR's size estimate ends [bytes from the start of the buffer];
            called only when ``length`` is beyond ``end`` and its 4-byte rounding. None (or
            returning None): the type's estimate is its exact size.

    Raises:
        CdrLengthError: For trailing bytes that are no such padding, with how many and where.
    """
    if length == end or length == _round4(end):
        return
    padded = None if estimate is None else estimate()
    if padded is not None and length in (padded, _round4(padded)):
        return
    allowed = f"{_round4(end)}" if padded in (None, end) else f"{_round4(end)} or {padded}"
    raise CdrLengthError(
        f"{type_name} ends at byte {end} but the message has {length} bytes: {length - end} "
        f"bytes of trailing data, more than the padding a ROS 2 writer adds (to {allowed} "
        f"bytes); the writer's definition of {type_name} differs from this one"
    )


def _header_tail(frame_id: str) -> tuple[bytes, int]:
    """The frame_id part of a std_msgs/Header, and the padding that 8-aligns what follows."""
    tail = _cdr_string(frame_id, 8)  # after the stamp: already 4-aligned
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
        sec, nanosec = _stamp(t_s)
        _check_finite(values)
        return self._format.pack(_ENCAPSULATION, sec, nanosec, self._tail, *values)


def _stamp(t_s: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a stamp ``t_s`` [s] rounded to the nanosecond (finite, >= 0)."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"stamp time must be finite and >= 0 s, got {t_s}")
    return divmod(round(t_s * 1e9), 1_000_000_000)


def _check_finite(values: tuple[Any, ...]) -> None:
    """Refuse a non-finite float among ``values`` (others are left to :mod:`struct`)."""
    try:
        if all(map(math.isfinite, values)):  # one pass in C: the common case
            return
    except (TypeError, OverflowError):  # a value that is no number, or an int beyond float
        pass
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"non-finite field value {v}")


class StampedReader(Protocol):
    """Reads a serialized stamped message in place: its stamp and the fields a reader needs."""

    def read(
        self, raw: bytes, type_name: str = "the message"
    ) -> tuple[int, int, tuple[Any, ...]]:
        """``(stamp sec, stamp nanosec, fields)``; ValueError says why the bytes are not one."""
        ...


class StampedUnpacker:
    """Reads messages of one type whose body is a Header (any frame_id) then plain fields.

    The inverse of :class:`StampedPacker` for little-endian CDR, the encapsulation every ROS 2
    middleware on these hosts writes.

    Args:
        body_format: :mod:`struct` format of the fields after the header, as for the packer.
    """

    def __init__(self, body_format: str) -> None:
        self._body = struct.Struct(f"<{body_format.lstrip('<')}")

    def unpack(self, raw: bytes) -> tuple[int, int, tuple[Any, ...]] | None:
        """``(stamp sec [s], stamp nanosec [ns], field values)`` of a serialized message.

        The stamp comes as it is in the bytes (it may be before 0 or out of range: the caller
        checks it). None when the bytes cannot be this message (:meth:`read` says why).
        """
        try:
            return self.read(raw)
        except ValueError:
            return None

    def read(
        self, raw: bytes, type_name: str = "the message"
    ) -> tuple[int, int, tuple[Any, ...]]:
        """What :meth:`unpack` returns, or an error saying why the bytes are no such message.

        Raises:
            ValueError: Bytes shorter than the header or the fields, another encapsulation
                (big endian, XCDR2), a frame_id running past the end, or
                :class:`CdrLengthError` for trailing data (:func:`check_cdr_end`; these types
                hold no sequence, so Fast CDR's estimate is their exact size).
        """
        sec, nanosec, frame_length = _header_fields(raw, type_name)
        # The fields start 8-aligned in the payload, which begins after the 4-byte encapsulation.
        offset = 4 + ((12 + frame_length + 7) & ~7)
        end = offset + self._body.size
        if end > len(raw):
            raise ValueError(f"{type_name} is cut short: its fields end at byte {end}, "
                             f"the message has {len(raw)} bytes")
        check_cdr_end(len(raw), end, type_name)
        return sec, nanosec, self._body.unpack_from(raw, offset)


class HeaderReader:
    """Reads the header stamp of any stamped message (std_msgs/Header first), nothing else.

    For a reader that needs a message's stamp only (the monitor counting a stream): the rest
    of the message is not looked at, so its fields are neither read nor checked.
    """

    def read(
        self, raw: bytes, type_name: str = "the message"
    ) -> tuple[int, int, tuple[Any, ...]]:
        """``(stamp sec, stamp nanosec, ())`` of a serialized stamped message.

        Raises:
            ValueError: Bytes shorter than a header, another encapsulation (big endian,
                XCDR2), or a frame_id running past the end.
        """
        sec, nanosec, frame_length = _header_fields(raw, type_name)
        if 16 + frame_length > len(raw):
            raise ValueError(f"{type_name}'s frame_id of {frame_length} bytes runs past the "
                             f"end of the message ({len(raw)} bytes)")
        return sec, nanosec, ()


class JointStateReader:
    """Reads a sensor_msgs/JointState's stamp and its first joint's position and velocity."""

    _u32 = struct.Struct("<I")
    _f64 = struct.Struct("<d")

    def read(
        self, raw: bytes, type_name: str = "JointState"
    ) -> tuple[int, int, tuple[float | None, float | None]]:
        """``(stamp sec, stamp nanosec, (position[0], velocity[0]))``, None for an empty one.

        Offsets are counted in the payload (after the 4-byte encapsulation), where CDR aligns
        each primitive to its size: the sequence lengths and strings to 4, the float64s to 8.

        Raises:
            ValueError: Bytes that are no little-endian CDR JointState, or are cut short.
        """
        sec, nanosec, frame_length = _header_fields(raw, type_name)
        size = len(raw) - 4
        try:
            offset = _round4(12 + frame_length)
            (names,) = self._u32.unpack_from(raw, 4 + offset)
            offset += 4
            if 4 * names > size - offset:
                raise ValueError(f"{type_name} names {names} joints in {len(raw)} bytes")
            for _ in range(names):
                (length,) = self._u32.unpack_from(raw, 4 + _round4(offset))
                offset = _round4(offset) + 4 + length
            firsts: list[float | None] = []
            for _ in ("position", "velocity"):
                offset = _round4(offset)
                (count,) = self._u32.unpack_from(raw, 4 + offset)
                offset += 4
                if count == 0:
                    firsts.append(None)
                    continue
                offset = (offset + 7) & ~7
                if offset + 8 * count > size:
                    raise ValueError(f"{type_name} has {count} values past its end "
                                     f"({len(raw)} bytes)")
                firsts.append(self._f64.unpack_from(raw, 4 + offset)[0])
                offset += 8 * count
        except struct.error:
            raise ValueError(f"{type_name} is cut short ({len(raw)} bytes)") from None
        return sec, nanosec, (firsts[0], firsts[1])


def _header_fields(raw: bytes, type_name: str) -> tuple[int, int, int]:
    """``(sec, nanosec, frame_id length)`` of little-endian CDR that starts with a Header."""
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
        raise ValueError(f"{type_name} is not little-endian CDR of a stamped message "
                         f"({len(raw)} bytes)")
    sec, nanosec, frame_length = _STAMP_AND_FRAME_LENGTH.unpack_from(raw, 4)
    return int(sec), int(nanosec), int(frame_length)


def header_frame_id(raw: bytes) -> str | None:
    """The header's frame_id of a serialized stamped message (little-endian CDR), or None."""
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
        return None
    n = int.from_bytes(raw[12:16], "little")
    if n == 0 or 16 + n > len(raw):
        return None
    try:
        return raw[16 : 16 + n - 1].decode()
    except UnicodeDecodeError:
        return None


#: geometry_msgs/WrenchStamped: force x, y, z, torque x, y, z [N, N m].
WRENCH_STAMPED = "6d"
#: robochlam_msgs/StrainGauge: voltage, zero_voltage, drift, force, uncertainty, provisional,
#: (3 bytes padding), trial.
STRAIN_GAUGE = "5d?3xI"
#: robochlam_msgs/Actuation up to its harmonic amplitudes: amplitude, effective_amplitude,
#: angular_frequency, phase, base_angle, base_angular_rate, state, (3 bytes padding), cycle.
ACTUATION_FIXED = "6dB3xI"


def thrust_wrench_packer(frame_id: str = "swimmer_body") -> StampedPacker:
    """A packer of thrust/measured: ``pack(t_s, force_x, 0.0, 0.0, 0.0, 0.0, 0.0)``."""
    return StampedPacker(frame_id, WRENCH_STAMPED)


def strain_gauge_packer(frame_id: str = "swimmer_body") -> StampedPacker:
    """A packer of strain_gauge/reading.

    ``pack(t_s, voltage, zero, drift, force, sigma, provisional, trial)``.
    """
    return StampedPacker(frame_id, STRAIN_GAUGE)


def actuation_packer(n_harmonics: int, frame_id: str = "tail_base") -> StampedPacker:
    """A packer of actuator/actuation with ``n_harmonics`` (>= 1) harmonic amplitudes.

    ``pack(t_s, amplitude, effective_amplitude, angular_frequency, phase, base_angle,
    base_angular_rate, state, cycle, n_harmonics, *harmonic_amplitudes)`` [rad, rad/s].
    """
    if n_harmonics < 1:
        raise ValueError(f"n_harmonics must be >= 1, got {n_harmonics}")
    # After the fixed fields: the sequence's length and its 8-aligned float64s.
    return StampedPacker(frame_id, f"{ACTUATION_FIXED}I4x{n_harmonics}d")


class ActuationFields(NamedTuple):
    """The fields of a robochlam_msgs/Actuation read in place (names as in the message)."""

    sec: int
    nanosec: int
    amplitude: float
    effective_amplitude: float
    angular_frequency: float
    phase: float
    base_angle: float
    base_angular_rate: float
    state: int
    cycle: int
    harmonic_amplitudes: tuple[float, ...]


class ActuationReader:
    """Reads a serialized robochlam_msgs/Actuation in place (the inverse of its packer)."""

    _fixed = struct.Struct(f"<{ACTUATION_FIXED}I")

    def read(self, raw: bytes, type_name: str = "Actuation") -> ActuationFields:
        """Every field of the message.

        Raises:
            ValueError: Bytes that are no little-endian CDR Actuation: cut short, another
                encapsulation, or a harmonic sequence longer than the bytes.
        """
        sec, nanosec, frame_length = _header_fields(raw, type_name)
        offset = 4 + ((12 + frame_length + 7) & ~7)  # the body starts 8-aligned
        end = offset + self._fixed.size
        if end > len(raw):
            raise ValueError(f"{type_name} is cut short: its fields end at byte {end}, "
                             f"the message has {len(raw)} bytes")
        amplitude, effective, omega, phase, angle, rate, state, cycle, n = (
            self._fixed.unpack_from(raw, offset))
        # The float64s of the sequence start 8-aligned after its length (at an 8-aligned end).
        start = end + 4
        if n and n > (len(raw) - start) // 8:
            raise ValueError(f"{type_name} holds {n} harmonic amplitudes past its end "
                             f"({len(raw)} bytes)")
        harmonics = struct.unpack_from(f"<{n}d", raw, start) if n else ()
        return ActuationFields(sec, nanosec, amplitude, effective, omega, phase, angle, rate,
                               state, cycle, harmonics)


class JointStatePacker:
    """Packs sensor_msgs/JointState of one joint: position and velocity, no effort.

    Args:
        joint: The joint's name.
        frame_id: The header's frame.
    """

    def __init__(self, joint: str, frame_id: str = "") -> None:
        tail, _ = _header_tail(frame_id)
        name = joint.encode() + b"\x00"
        # After the header: name, a sequence of one string (its length and the string's,
        # 4-aligned), position's length (4-aligned) and its one float64 (8-aligned).
        head = bytearray(tail)
        for chunk, alignment in ((struct.pack("<II", 1, len(name)) + name, 4),
                                 (struct.pack("<I", 1), 4), (b"", 8)):
            head += _pad(8 + len(head), alignment) + chunk  # offsets count from the stamp
        # Position ends 8-aligned: velocity's length, padding to its float64; effort's length 0
        # and the padding to its (absent) float64s, as rclpy writes it.
        middle = struct.pack("<I", 1) + _pad(4, 8)
        self._format = struct.Struct(f"<4siI{len(head)}sd{len(middle)}sdI4x")
        self._head, self._middle = bytes(head), middle

    def pack(self, t_s: float, position: float, velocity: float) -> bytes:
        """The serialized message stamped ``t_s`` [s] with the joint's position and velocity.

        Raises:
            ValueError: A non-finite or negative stamp, or a non-finite position or velocity.
        """
        sec, nanosec = _stamp(t_s)
        _check_finite((position, velocity))
        return self._format.pack(_ENCAPSULATION, sec, nanosec, self._head, position,
                                 self._middle, velocity, 0)


def _cdr_string(text: str, offset: int) -> bytes:
    """A CDR string (4-aligned length with the NUL, then the bytes) written at ``offset``."""
    data = text.encode() + b"\x00"
    return _pad(offset, 4) + struct.pack("<I", len(data)) + data


def pack_tail_shape(
    t_s: float,
    source: str,
    length_m: float,
    valid: bool,
    confidence: float,
    reason: str,
    s_m: np.ndarray,
    x_m: np.ndarray,
    y_m: np.ndarray,
    frame_id: str = "tail_base",
) -> bytes:
    """A serialized robochlam_msgs/TailShape: rclpy's layout of the same message, padding zeroed.

    Building the message in Python (three float64 lists, checked element by element) and
    serializing it cost the tracker node about 0.3 ms a frame; this costs a few microseconds.

    Raises:
        ValueError: A non-finite or negative stamp, a non-finite length, or arrays of
            different lengths.
    """
    sec, nanosec = _stamp(t_s)
    if not math.isfinite(length_m):
        raise ValueError(f"non-finite tail length {length_m}")
    arrays = [np.ascontiguousarray(a, dtype="<f8").ravel() for a in (s_m, x_m, y_m)]
    if len({a.size for a in arrays}) != 1:
        raise ValueError(f"s, x and y differ in length: {[a.size for a in arrays]}")
    # Offsets count from the payload (after the encapsulation), where CDR alignment starts.
    out = bytearray(struct.pack("<iI", sec, nanosec))
    for text in (frame_id, source):
        out += _cdr_string(text, len(out))
    out += _pad(len(out), 8) + struct.pack("<d?", float(length_m), bool(valid))
    out += _pad(len(out), 8) + struct.pack("<d", float(confidence))
    out += _cdr_string(reason, len(out))
    for a in arrays:
        out += _pad(len(out), 4) + struct.pack("<I", a.size)
        out += _pad(len(out), 8) + a.tobytes()
    return _ENCAPSULATION + bytes(out)


def pack_thrust_batch(
    t_s: np.ndarray,
    force_n: np.ndarray,
    provisional: bool,
    trial: int,
    frame_id: str = "swimmer_body",
) -> bytes:
    """A serialized robochlam_msgs/ThrustBatch stamped with its newest sample (rclpy's layout).

    Args:
        t_s: Sample stamps [s] (finite, >= 0), oldest first; at least one.
        force_n: Thrust of each sample [N] (finite).
        provisional: The newest sample's flag.
        trial: The newest sample's trial counter.
        frame_id: The header's frame.

    Raises:
        ValueError: No samples, arrays of different lengths, a non-finite or negative stamp
            or a non-finite force.
    """
    t = np.ascontiguousarray(t_s, dtype="<f8").ravel()
    f = np.ascontiguousarray(force_n, dtype="<f8").ravel()
    if t.size == 0 or t.size != f.size:
        raise ValueError(f"a batch needs as many stamps as forces, at least one: "
                         f"{t.size} stamps, {f.size} forces")
    if not (np.isfinite(t).all() and t.min() >= 0.0):
        raise ValueError("sample stamps must be finite and >= 0 s")
    if not np.isfinite(f).all():
        raise ValueError("non-finite force in the batch")
    sec, nanosec = _stamp(float(t[-1]))
    out = bytearray(struct.pack("<iI", sec, nanosec))
    out += _cdr_string(frame_id, len(out))
    for a in (t, f):
        out += _pad(len(out), 4) + struct.pack("<I", a.size)
        out += _pad(len(out), 8) + a.tobytes()
    out += struct.pack("<?", bool(provisional))
    out += _pad(len(out), 4) + struct.pack("<I", int(trial) % 2**32)
    return _ENCAPSULATION + bytes(out)


def read_thrust_batch(
    raw: bytes,
) -> tuple[int, int, str, np.ndarray, np.ndarray, bool, int]:
    """A serialized robochlam_msgs/ThrustBatch read in place (the arrays are views of ``raw``).

    Returns:
        (stamp sec, stamp nanosec, frame_id, t [s], force [N], provisional, trial); the values
        as they are in the bytes (the caller checks them).

    Raises:
        ValueError: Bytes that are not little-endian CDR of this message, cut short, with
            arrays of different lengths, or with trailing data (:func:`check_cdr_end`).
    """
    name = "ThrustBatch"
    if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
        raise ValueError(f"{name} is not little-endian CDR ({len(raw)} bytes)")
    sec, nanosec, n = _STAMP_AND_FRAME_LENGTH.unpack_from(raw, 4)
    offset = 16 + n  # bytes from the start of the buffer; the payload starts at 4
    if n == 0 or offset > len(raw):
        raise ValueError(f"{name}'s frame_id runs past the end of its {len(raw)} bytes")
    try:
        frame_id = bytes(raw[16 : offset - 1]).decode()
    except UnicodeDecodeError:
        raise ValueError(f"{name}'s frame_id is not UTF-8") from None
    arrays = []
    for field_name in ("t", "force"):
        offset += (-(offset - 4)) % 4
        if offset + 4 > len(raw):
            raise ValueError(f"{name} is cut short before {field_name}")
        count = int.from_bytes(raw[offset : offset + 4], "little")
        offset += 4
        if count:
            offset += (-(offset - 4)) % 8
        end = offset + 8 * count
        if end > len(raw):
            raise ValueError(f"{name} is cut short in {field_name}: {count} values need "
                             f"byte {end}, the message has {len(raw)} bytes")
        arrays.append(np.frombuffer(raw, dtype="<f8", count=count, offset=offset))
        offset = end
    if offset + 1 > len(raw):
        raise ValueError(f"{name} is cut short before provisional")
    provisional = raw[offset] != 0
    offset += 1
    offset += (-(offset - 4)) % 4
    if offset + 4 > len(raw):
        raise ValueError(f"{name} is cut short before trial")
    trial = int.from_bytes(raw[offset : offset + 4], "little")
    check_cdr_end(len(raw), offset + 4, name)
    t, f = arrays
    if t.size != f.size:
        raise ValueError(f"{name} has {t.size} stamps for {f.size} forces")
    return sec, nanosec, frame_id, t, f, provisional, trial


class ImageFields(NamedTuple):
    """A sensor_msgs/Image read in place (:func:`read_image`); ``data`` is a view of the bytes."""

    sec: int
    nanosec: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: bool
    step: int
    data: memoryview


def pack_image(frame: np.ndarray, stamp: float | tuple[int, int], frame_id: str = "camera"
               ) -> bytes:
    """A serialized sensor_msgs/Image of a mono8 (H x W) or bgr8 (H x W x 3) uint8 frame.

    ``stamp``: seconds (finite, >= 0), or the header's ``(sec, nanosec)`` as they are. rclpy's
    layout of the same message (its padding zeroed), built in one copy of the pixels: building
    the rosidl message and serializing it cost the virtual rig about 0.4 ms a 720x480 frame.

    Raises:
        ValueError: A frame that is not uint8 mono8 or bgr8, or a bad stamp.
    """
    if frame.dtype != np.uint8 or not (
            frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 3)):
        raise ValueError(f"frames must be uint8 HxW or HxWx3, got {frame.dtype} {frame.shape}")
    sec, nanosec = stamp if isinstance(stamp, tuple) else _stamp(stamp)
    encoding = "mono8" if frame.ndim == 2 else "bgr8"
    height, width = int(frame.shape[0]), int(frame.shape[1])
    step = width * (3 if frame.ndim == 3 else 1)
    head = bytearray(struct.pack("<iI", sec, nanosec))
    head += _cdr_string(frame_id, len(head))
    head += _pad(len(head), 4) + struct.pack("<II", height, width)
    head += _cdr_string(encoding, len(head))
    head += struct.pack("<?", False)  # is_bigendian
    head += _pad(len(head), 4) + struct.pack("<II", step, height * step)
    return _ENCAPSULATION + bytes(head) + np.ascontiguousarray(frame).data


def read_image(raw: bytes, type_name: str = "Image") -> ImageFields:
    """The fields of a serialized sensor_msgs/Image, its pixels a view of ``raw`` (no copy).

    Raises:
        ValueError: Bytes that are no little-endian CDR Image, are cut short, or go on after
            the pixels further than a writer pads (:func:`check_cdr_end`).
    """
    sec, nanosec, frame_length = _header_fields(raw, type_name)
    size = len(raw)
    view = memoryview(raw)
    frame_id = header_frame_id(raw)
    if frame_id is None:
        raise ValueError(f"{type_name}'s frame_id is damaged or runs past its end ({size} bytes)")
    try:
        offset = _round4(12 + frame_length)  # in the payload: after the frame_id's bytes
        height, width, enc_length = struct.unpack_from("<III", raw, 4 + offset)
        offset += 12
        if 4 + offset + enc_length > size:
            raise ValueError(f"{type_name}'s encoding runs past its end ({size} bytes)")
        encoding = bytes(view[4 + offset : 4 + offset + enc_length]).rstrip(b"\x00").decode()
        offset += enc_length
        (bigendian,) = struct.unpack_from("<?", raw, 4 + offset)
        offset = _round4(offset + 1)
        step, length = struct.unpack_from("<II", raw, 4 + offset)
        offset += 8
    except (struct.error, UnicodeDecodeError):
        raise ValueError(f"{type_name} is cut short or damaged ({size} bytes)") from None
    if 4 + offset + length > size:
        raise ValueError(f"{type_name} has {length} bytes of pixels past its end ({size} bytes)")
    check_cdr_end(size, 4 + offset + length, type_name)
    return ImageFields(int(sec), int(nanosec), frame_id, int(height), int(width), encoding,
                       bool(bigendian), int(step), view[4 + offset : 4 + offset + length])


def _pad(offset: int, alignment: int) -> bytes:
    """The zero bytes that align ``offset`` (in the payload) to ``alignment``."""
    return b"\x00" * ((-offset) % alignment)


#: Reads thrust/measured and thrust/predicted: fields (force x, y, z, torque x, y, z).
WRENCH_STAMPED_READER = StampedUnpacker(WRENCH_STAMPED)
#: Reads strain_gauge/reading: fields (voltage, zero, drift, force, sigma, provisional, trial).
STRAIN_GAUGE_READER = StampedUnpacker(STRAIN_GAUGE)
#: Reads actuator/actuation: every field (:class:`ActuationFields`).
ACTUATION_READER = ActuationReader()
#: Reads the stamp of any stamped message (a stream counted by its stamps).
HEADER_READER = HeaderReader()
#: Reads actuator/joint_states: the stamp and the first joint's position and velocity.
JOINT_STATE_READER = JointStateReader()
