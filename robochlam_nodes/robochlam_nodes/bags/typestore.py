"""The one typestore of the project: ROS 2 Jazzy types plus robochlam_msgs from its .msg files.

The .msg files are found through the ament index (``AMENT_PREFIX_PATH`` ->
``share/robochlam_msgs/msg``) and, when the package is not installed, in the repository
(``robochlam_msgs/msg`` beside the ``robochlam_nodes`` package source).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from robochlam_nodes.bags.errors import BagError

PACKAGE = "robochlam_msgs"
_REPO_MSG_DIR = Path(__file__).resolve().parents[3] / PACKAGE / "msg"


def robochlam_msg_dir(ament_prefix_path: str | None = None) -> Path:
    """Directory holding robochlam_msgs' .msg files.

    Args:
        ament_prefix_path: Colon-separated install prefixes; None reads ``AMENT_PREFIX_PATH``.

    Returns:
        The first ``<prefix>/share/robochlam_msgs/msg`` that holds .msg files, else the
        repository's ``robochlam_msgs/msg``.

    Raises:
        BagError: If neither location holds .msg files.
    """
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "") if ament_prefix_path is None else (
        ament_prefix_path
    )
    candidates = [Path(p) / "share" / PACKAGE / "msg" for p in prefixes.split(os.pathsep) if p]
    candidates.append(_REPO_MSG_DIR)
    for candidate in candidates:
        if candidate.is_dir() and any(candidate.glob("*.msg")):
            return candidate
    raise BagError(
        f"cannot find {PACKAGE} message files: looked in "
        + ", ".join(str(c) for c in candidates)
    )


@functools.lru_cache(maxsize=4)
def _typestore_from(msg_dir: Path) -> Typestore:
    store = _rosbags_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for path in sorted(msg_dir.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


def get_typestore(msg_dir: Path | None = None) -> Typestore:
    """The ROS 2 Jazzy typestore with robochlam_msgs registered (cached per directory).

    Args:
        msg_dir: Directory of robochlam_msgs .msg files; None locates it with
            :func:`robochlam_msg_dir`.

    Returns:
        A typestore that serializes, deserializes and generates definitions for every standard
        Jazzy type and every ``robochlam_msgs/msg/*`` type.
    """
    if msg_dir is None:
        return _default_typestore(os.environ.get("AMENT_PREFIX_PATH", ""))
    return _typestore_from(Path(msg_dir).resolve())


@functools.lru_cache(maxsize=4)
def _default_typestore(ament_prefix_path: str) -> Typestore:
    return _typestore_from(robochlam_msg_dir(ament_prefix_path).resolve())


def robochlam_types(store: Typestore | None = None) -> list[str]:
    """Names of the registered robochlam_msgs types (``robochlam_msgs/msg/X``), sorted."""
    store = store or get_typestore()
    return sorted(name for name in store.types if name.startswith(f"{PACKAGE}/msg/"))
