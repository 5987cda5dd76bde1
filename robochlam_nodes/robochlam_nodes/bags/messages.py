"""Build and serialize messages with the project's typestore (no rclpy).

For tools and tests that write bags without ROS: ``make("geometry_msgs/msg/WrenchStamped",
header=header(t_s, "swimmer_body"), ...)`` builds a message with every field not given set to
its zero value, and :func:`serialize` turns it into the CDR bytes rclpy would deliver.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys.base import Nodetype
from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.errors import UnknownMessageTypeError
from robochlam_nodes.bags.typestore import get_typestore

_BASE, _NAME, _ARRAY = Nodetype.BASE, Nodetype.NAME, Nodetype.ARRAY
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
    """Decode CDR bytes of ``msgtype``."""
    store = store or get_typestore()
    if msgtype not in store.types:
        raise UnknownMessageTypeError(f"unknown message type {msgtype!r}")
    return store.deserialize_cdr(raw, msgtype)
