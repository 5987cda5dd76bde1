"""Build and serialize messages with the project's typestore (no rclpy).

For tools and tests that write bags without ROS: ``make("geometry_msgs/msg/WrenchStamped",
header=header(t_s, "swimmer_body"), ...)`` builds a message with every field not given set to
its zero value, and :func:`serialize` turns it into the CDR bytes rclpy would deliver.

:func:`deserialize` is the project's one decoder of CDR bytes (the bag reader, analyze, fit,
track and the view bridge decode through it): it accepts the padding ROS 2 writers leave after
the last field and refuses anything else there (:func:`~robochlam_nodes.ros.cdr.check_cdr_end`,
the rule the in-place readers of ``ros/cdr.py`` apply too).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys.base import Nodetype
from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.errors import UnknownMessageTypeError
from robochlam_nodes.bags.typestore import get_typestore
from robochlam_nodes.ros.cdr import check_cdr_end

_BASE, _NAME, _ARRAY, _SEQUENCE = Nodetype.BASE, Nodetype.NAME, Nodetype.ARRAY, Nodetype.SEQUENCE
#: CDR sizes of the primitive types [bytes] (also their alignment, XCDR1 caps it at 8).
_SIZES = {
    "bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float32": 4, "int64": 8, "uint64": 8, "float64": 8,
}
_NUMPY = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def stamp_fields(t_s: float) -> tuple[int, int]:
    """(sec, nanosec) of a time in seconds (nanosec in [0, 1e9))."""
    total = round(t_s * 1e9)
    sec, nsec = divmod(total, 1_000_000_000)
    return int(sec), int(nsec)


def stamp_seconds(stamp: Any) -> float:
    """Seconds of a builtin_interfaces/Time (any object with ``sec`` and ``nanosec``)."""
    return stamp.sec + stamp.nanosec * 1e-9


def _zero(store: Typestore, node: tuple) -> Any:
    kind, spec = node
    if kind == _BASE:
        name = spec[0]
        if name == "string":
            return ""
        return False if name == "bool" else (0.0 if name.startswith("float") else 0)
    if kind == _NAME:
        return make(spec, store=store)
    if kind == _ARRAY:
        sub, length = spec
        if sub[0] == _BASE and sub[1][0] in _NUMPY:
            return np.zeros(length, dtype=_NUMPY[sub[1][0]])
        return [_zero(store, sub) for _ in range(length)]
    sub, _ = spec
    if sub[0] == _BASE and sub[1][0] in _NUMPY:
        return np.zeros(0, dtype=_NUMPY[sub[1][0]])
    return []


def make(msgtype: str, store: Typestore | None = None, **fields: Any) -> Any:
    """A message of ``msgtype`` with the given fields and zero values elsewhere.

    Raises:
        UnknownMessageTypeError: If the typestore has no such type.
        TypeError: For a field the type does not have.
    """
    store = store or get_typestore()
    if msgtype not in store.types:
        raise UnknownMessageTypeError(f"unknown message type {msgtype!r}")
    _, fielddefs = store.fielddefs[msgtype]
    names = {name for name, _ in fielddefs}
    if unknown := sorted(set(fields) - names):
        raise TypeError(f"{msgtype} has no field {', '.join(unknown)}")
    values = {
        name: fields[name] if name in fields else _zero(store, node) for name, node in fielddefs
    }
    return store.types[msgtype](**values)


def header(t_s: float, frame_id: str = "", store: Typestore | None = None) -> Any:
    """A std_msgs/Header stamped ``t_s`` [s]."""
    sec, nsec = stamp_fields(t_s)
    store = store or get_typestore()
    stamp = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def serialize(msg: Any, store: Typestore | None = None) -> bytes:
    """CDR bytes of a typestore message (``bytes``, which rclpy's raw publish accepts)."""
    store = store or get_typestore()
    return bytes(store.serialize_cdr(msg, msg.__msgtype__))


def deserialize(raw: bytes, msgtype: str, store: Typestore | None = None) -> Any:
    """Decode CDR bytes of ``msgtype`` (either endianness), padding after the last field allowed.

    Raises:
        UnknownMessageTypeError: If the typestore has no such type.
        SerdeError: For bytes that are no ``msgtype`` (another encapsulation, cut short, a bad
            string).
        CdrLengthError: For trailing data beyond the padding ROS 2 writers add (a ValueError
            saying how many bytes and where the message ends).
    """
    store = store or get_typestore()
    if msgtype not in store.types:
        raise UnknownMessageTypeError(f"unknown message type {msgtype!r}")
    if len(raw) < 4 or bytes(raw[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise SerdeError(f"{msgtype}: invalid or unsupported CDR encapsulation")
    msgdef = store.get_msgdef(msgtype)
    # rosbags' deserialize_cdr refuses more than 3 bytes after the last field: decode with its
    # generated function, which says where the message ends, and judge the rest here.
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    try:
        msg, end = func(raw[4:], 0, msgdef.cls, store)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
        raise SerdeError(f"could not deserialize {msgtype}: {exc}") from None
    def estimate() -> int | None:
        size = fastcdr_estimate(msg, msgtype, store)
        return None if size is None else 4 + size

    check_cdr_end(len(raw), 4 + end, msgtype, estimate)
    return msg


class _NoEstimate(Exception):
    pass


def fastcdr_estimate(msg: Any, msgtype: str, store: Typestore | None = None) -> int | None:
    """Payload size [bytes] Fast CDR estimates for ``msg`` (the buffer ``rmw_serialize`` fills).

    The rosidl_typesupport_fastrtps_c ``get_serialized_size`` of the message: each field's
    alignment and size in turn from offset 0 of the payload, where a sequence of primitives
    adds the alignment of its elements even when it holds none (the serializer writes no
    such alignment, so an empty sequence of 8-byte values may leave 4 bytes unwritten at the
    end). Checked against rclpy's ``serialize_message`` for every type the project reads
    (tests/unit/bags/test_rclpy_bytes.py). None for a type holding a wstring (the estimate is
    then taken as the exact size).
    """
    store = store or get_typestore()
    try:
        return _estimate_fields(store, msgtype, msg, 0)
    except _NoEstimate:
        return None


def _estimate_fields(store: Typestore, msgtype: str, msg: Any, offset: int) -> int:
    for name, (kind, spec) in store.fielddefs[msgtype][1]:
        offset = _estimate_field(store, kind, spec, getattr(msg, name), offset)
    return offset


def _estimate_field(store: Typestore, kind: int, spec: Any, value: Any, offset: int) -> int:
    if kind == _NAME:
        return _estimate_fields(store, spec, value, offset)
    if kind == _BASE:
        if spec[0] == "string":  # length, the bytes and the NUL
            return _align(offset, 4) + 4 + len(value.encode()) + 1
        if spec[0] == "wstring":
            raise _NoEstimate  # no rclpy type here to check its estimate against
        size = _SIZES[spec[0]]
        return _align(offset, size) + size
    (sub_kind, sub_spec), _ = spec
    if kind == _SEQUENCE:
        offset = _align(offset, 4) + 4  # the length
    if sub_kind == _BASE and sub_spec[0] in _SIZES:
        size = _SIZES[sub_spec[0]]
        return _align(offset, size) + len(value) * size  # aligned even when empty
    for item in value:
        offset = _estimate_field(store, sub_kind, sub_spec, item, offset)
    return offset


def _align(offset: int, size: int) -> int:
    return offset + (-offset) % size
