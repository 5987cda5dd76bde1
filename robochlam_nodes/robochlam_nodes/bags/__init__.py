"""ROS-free rosbag2 layer: one typestore, a raw-bytes recorder core, a reader and a replay schedule.

Bags are rosbag2 directories written with rosbags (mcap by default, sqlite3 on request) with the
message definitions embedded, so other tools decode robochlam_msgs without the package. Nothing
here imports rclpy: the recorder and player nodes feed these classes the serialized bytes rclpy
delivers with ``raw=True`` and publish the bytes these classes return.
"""

from typing import TYPE_CHECKING

from robochlam_nodes.lazy import lazy_attributes

if TYPE_CHECKING:
    from robochlam_nodes.bags.errors import (
        BagError,
        BagFormatError,
        BagNotFoundError,
        BagWriteError,
        EmptyTopicError,
        UnknownMessageTypeError,
        UnknownTopicError,
    )
    from robochlam_nodes.bags.messages import deserialize, header, make, serialize
    from robochlam_nodes.bags.reader import BagMessage, BagReader, RawBagMessage, TopicSummary
    from robochlam_nodes.bags.replay import ReplayConfig, ReplayItem, clock_message, replay_schedule
    from robochlam_nodes.bags.typestore import get_typestore, robochlam_msg_dir
    from robochlam_nodes.bags.writer import BagRecorder, RecorderClosedError, StopFlag, qos_profile

#: Public name -> the submodule defining it, imported on first use (PEP 562): importing
#: one submodule, or this package, does not import the others.
_LAZY = {
    "BagError": "robochlam_nodes.bags.errors",
    "BagFormatError": "robochlam_nodes.bags.errors",
    "BagMessage": "robochlam_nodes.bags.reader",
    "BagNotFoundError": "robochlam_nodes.bags.errors",
    "BagReader": "robochlam_nodes.bags.reader",
    "BagRecorder": "robochlam_nodes.bags.writer",
    "BagWriteError": "robochlam_nodes.bags.errors",
    "EmptyTopicError": "robochlam_nodes.bags.errors",
    "RawBagMessage": "robochlam_nodes.bags.reader",
    "RecorderClosedError": "robochlam_nodes.bags.writer",
    "ReplayConfig": "robochlam_nodes.bags.replay",
    "ReplayItem": "robochlam_nodes.bags.replay",
    "StopFlag": "robochlam_nodes.bags.writer",
    "TopicSummary": "robochlam_nodes.bags.reader",
    "UnknownMessageTypeError": "robochlam_nodes.bags.errors",
    "UnknownTopicError": "robochlam_nodes.bags.errors",
    "clock_message": "robochlam_nodes.bags.replay",
    "deserialize": "robochlam_nodes.bags.messages",
    "get_typestore": "robochlam_nodes.bags.typestore",
    "header": "robochlam_nodes.bags.messages",
    "make": "robochlam_nodes.bags.messages",
    "qos_profile": "robochlam_nodes.bags.writer",
    "replay_schedule": "robochlam_nodes.bags.replay",
    "robochlam_msg_dir": "robochlam_nodes.bags.typestore",
    "serialize": "robochlam_nodes.bags.messages",
}

__all__ = [
    "BagError",
    "BagFormatError",
    "BagMessage",
    "BagNotFoundError",
    "BagReader",
    "BagRecorder",
    "BagWriteError",
    "EmptyTopicError",
    "RawBagMessage",
    "RecorderClosedError",
    "ReplayConfig",
    "ReplayItem",
    "StopFlag",
    "TopicSummary",
    "UnknownMessageTypeError",
    "UnknownTopicError",
    "clock_message",
    "deserialize",
    "get_typestore",
    "header",
    "make",
    "qos_profile",
    "replay_schedule",
    "robochlam_msg_dir",
    "serialize",
]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
