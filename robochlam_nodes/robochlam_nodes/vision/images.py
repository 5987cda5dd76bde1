"""sensor_msgs/Image fields <-> numpy frames (mono8, bgr8, rgb8), without ROS.

One implementation serves the live nodes (rclpy messages) and the offline tools (rosbags
messages): both carry height, width, encoding, step and data.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robochlam_nodes.vision.errors import FrameError

CHANNELS = {"mono8": 1, "bgr8": 3, "rgb8": 3}


def frame_from_image(msg: Any) -> np.ndarray:
    """The uint8 frame of an Image message (mono8 HxW, or bgr8 HxWx3; rgb8 is converted).

    Raises:
        FrameError: For another encoding or a data size that does not match the header.
    """
    channels = CHANNELS.get(msg.encoding)
    if channels is None:
        raise FrameError(f"unsupported image encoding {msg.encoding!r} (mono8, bgr8, rgb8)")
    # A view of the message's bytes (an array('B'), a serialized message's memoryview, a
    # bag's numpy array): no copy of the pixels.
    data = np.frombuffer(msg.data, dtype=np.uint8)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if data.size != height * step or step < width * channels:
        raise FrameError(f"malformed image: {data.size} bytes for {height} rows of step {step}")
    rows = data.reshape(height, step)[:, : width * channels]
    frame = rows.reshape(height, width, channels) if channels == 3 else rows
    if msg.encoding == "rgb8":
        frame = frame[:, :, ::-1]
    return np.ascontiguousarray(frame)
