"""ros2msg definitions of messages and services, as Foxglove and rosbag2/mcap expect them.

A message definition is the type's own text followed by every type it depends on, each after a
``====...`` line and ``MSG: pkg/Type`` (the concatenated format rosbag2 and mcap embed). The
project's typestore (``robochlam_nodes.bags.typestore``: ROS 2 Jazzy plus robochlam_msgs)
generates it. A service's request and response come from the ``.srv`` file found through the
ament index (``<prefix>/share/<pkg>/srv/<Name>.srv``, the Python environment's prefix last) or,
for robochlam_msgs, beside its .msg files; they are registered (as ``pkg/msg/Name_Request``,
rosbags' form) in a copy of that typestore kept for services (:func:`service_typestore`), so
the project's own typestore keeps exactly its message types, and advertised as
``pkg/srv/Name_Request`` and ``pkg/srv/Name_Response``. An empty part (std_srvs/Trigger's
request) has an empty definition.
"""

from __future__ import annotations

import functools
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.errors import BagError
from robochlam_nodes.bags.typestore import PACKAGE, get_typestore, robochlam_msg_dir
from robochlam_nodes.view.errors import SchemaError

#: Schema encoding of ROS 2 .msg text (the Foxglove WebSocket protocol's name for it).
ROS2MSG = "ros2msg"
#: Message encoding of the payloads: CDR bytes as they are on the wire.
CDR = "cdr"
_SEPARATOR = re.compile(r"^-{3,}\s*$", re.MULTILINE)


@dataclass(frozen=True, slots=True)
class ServiceDefinition:
    """A service type's request and response definitions (concatenated ros2msg text)."""

    srvtype: str
    request_type: str  # pkg/srv/Name_Request
    request: str
    response_type: str
    response: str


def message_definition(msgtype: str, store: Typestore | None = None) -> str:
    """The concatenated ros2msg definition of ``msgtype`` ("pkg/msg/Type").

    Raises:
        SchemaError: If the typestore does not know the type.
    """
    store = store or get_typestore()
    if msgtype not in store.types:
        raise SchemaError(f"no definition for message type {msgtype!r} in the typestore")
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text


def _srv_candidates(srvtype: str) -> list[Path]:
    package, kind, name = _split(srvtype)
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    # The ROS wheels install their share/ folders into the environment's own prefix.
    prefixes.append(sys.prefix)
    out = [Path(prefix) / "share" / package / kind / f"{name}.srv" for prefix in prefixes]
    if package == PACKAGE:
        try:
            out.append(robochlam_msg_dir().parent / kind / f"{name}.srv")
        except BagError:
            pass
    return out


def _split(srvtype: str) -> tuple[str, str, str]:
    parts = srvtype.split("/")
    if len(parts) != 3 or parts[1] != "srv" or not all(parts):
        raise SchemaError(f"service type {srvtype!r} is not of the form pkg/srv/Type")
    return parts[0], parts[1], parts[2]


def parse_srv(text: str) -> tuple[str, str]:
    """Split .srv text into the request and response .msg texts (at the ``---`` line).

    Raises:
        SchemaError: If the text has no separator line or more than one.
    """
    parts = _SEPARATOR.split(text)
    if len(parts) != 2:
        raise SchemaError(
            f"a .srv definition has exactly one '---' line between request and response, "
            f"found {len(parts) - 1}"
        )
    return parts[0].strip() + "\n", parts[1].strip() + "\n"


_SERVICE_STORES: dict[int, Typestore] = {}


def service_typestore(store: Typestore | None = None) -> Typestore:
    """The typestore holding the service parts: ROS 2 Jazzy plus the messages of ``store``.

    Args:
        store: The message typestore to extend (default: the project's); it is not changed.

    Returns:
        A separate typestore (one per ``store``) where :func:`service_definition` registers
        ``pkg/msg/Name_Request`` and ``pkg/msg/Name_Response``, to build or decode requests.
    """
    base = store or get_typestore()
    key = id(base)
    if key not in _SERVICE_STORES:
        extended = _rosbags_typestore(Stores.ROS2_JAZZY)
        extended.register({
            name: base.fielddefs[name] for name in base.types if name not in extended.types
        })
        _SERVICE_STORES[key] = extended
    return _SERVICE_STORES[key]


def service_definition(srvtype: str, store: Typestore | None = None) -> ServiceDefinition:
    """Request and response definitions of ``srvtype`` ("pkg/srv/Type"), cached per type.

    Args:
        srvtype: The service type.
        store: The message typestore whose types the service may use (default: the
            project's); the parts are registered in :func:`service_typestore` of it.

    Raises:
        SchemaError: If no .srv file is found or it does not parse.
    """
    return _service_definition(srvtype, service_typestore(store))


@functools.lru_cache(maxsize=64)
def _service_definition(srvtype: str, store: Typestore) -> ServiceDefinition:
    package, _, name = _split(srvtype)
    # rosbags keeps types as pkg/msg/Name: the parts live there, advertised as pkg/srv/Name_*.
    request_key, response_key = f"{package}/msg/{name}_Request", f"{package}/msg/{name}_Response"
    if request_key not in store.types and response_key not in store.types:
        candidates = _srv_candidates(srvtype)
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            raise SchemaError(
                f"no .srv file for {srvtype}: looked in " + ", ".join(str(c) for c in candidates)
            )
        request_text, response_text = parse_srv(path.read_text(encoding="utf-8"))
        types: dict = {}
        try:
            for text, key in ((request_text, request_key), (response_text, response_key)):
                if text.strip():  # an empty request (std_srvs/Trigger) has no type to register
                    types.update(get_types_from_msg(text, key))
            store.register(types)
        except Exception as error:  # rosbags raises several parser error types
            raise SchemaError(f"cannot parse {path}: {error}") from None
    return ServiceDefinition(
        srvtype=srvtype,
        request_type=f"{srvtype}_Request",
        request=_definition_or_empty(request_key, store),
        response_type=f"{srvtype}_Response",
        response=_definition_or_empty(response_key, store),
    )


def _definition_or_empty(msgtype: str, store: Typestore) -> str:
    return message_definition(msgtype, store) if msgtype in store.types else ""
