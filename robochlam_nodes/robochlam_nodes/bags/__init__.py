"""ROS-free rosbag2 layer: one typestore, a raw-bytes recorder core, a reader and a replay schedule.

Bags are rosbag2 directories written with rosbags (mcap by default, sqlite3 on request) with the
message definitions embedded, so other tools decode robochlam_msgs without the package. Nothing
here imports rclpy: the recorder and player nodes feed these classes the serialized bytes rclpy
delivers with ``raw=True`` and publish the bytes these classes return.
"""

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
