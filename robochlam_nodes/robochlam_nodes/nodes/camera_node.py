"""Camera node: publishes camera/image_raw and camera/camera_info from a real camera or a file.

Sources (``robochlam_nodes.rig.camera_source``): a V4L2 device (``source: /dev/video0`` or an
index such as ``0``) or a video file (``source: /path/run.avi``), which can loop and can run
faster than real time (``rate_factor``). Frames are mono8 or bgr8 (``mono``), stamped with the ROS
clock when they are grabbed. A reader thread does the blocking reads, so the executor is never
blocked; the node reports the frame rate, dropped frames and the end of a file on /diagnostics.
On the virtual rig the virtual rig node publishes these topics instead.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.rig.camera_source import CaptureSource, V4L2Source, VideoFileSource
from robochlam_nodes.rig.errors import FrameSourceError
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros.compose import node_main
from robochlam_nodes.ros.convert import image_to_msg
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import SENSOR


@dataclass(frozen=True, slots=True)
class CameraParams:
    """Parameters of the camera node."""

    source: str = field(
        default="/dev/video0",
        metadata=param("V4L2 device path or index, or a video file", read_only=True),
    )
    mono: bool = field(default=True, metadata=param("publish mono8 (else bgr8)", read_only=True))
    loop: bool = field(default=False, metadata=param("restart a file at its end", read_only=True))
    rate_factor: float = field(
        default=1.0,
        metadata=param("file playback speed (1: real time)", 0.01, 100.0, read_only=True),
    )
    frame_id: str = field(default="camera", metadata=param("frame of the images", read_only=True))

    def open(self) -> CaptureSource:
        """Open the source (FrameSourceError says what is wrong)."""
        if self.source.isdigit():
            return V4L2Source(int(self.source), mono=self.mono)
        if self.source.startswith("/dev/"):
            return V4L2Source(self.source, mono=self.mono)
        factor = self.rate_factor
        return VideoFileSource(
            Path(self.source),
            loop=self.loop,
            realtime=True,
            mono=self.mono,
            clock=lambda: time.monotonic() * factor,
            sleep=lambda s: time.sleep(s / factor),
        )


class CameraNode(Node):
    """Publishes frames of one camera source."""

    def __init__(self, **kwargs) -> None:
        super().__init__("camera", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, CameraParams)
        self.diagnostics = diag.Diagnostics(self, hardware_id=self.params.value.source)
        self._image_pub = self.create_publisher(Image, "camera/image_raw", SENSOR)
        self._info_pub = self.create_publisher(CameraInfo, "camera/camera_info", SENSOR)
        self.frames = 0
        self.finished = threading.Event()
        self._stop = threading.Event()
        try:
            self._source: CaptureSource | None = self.params.value.open()
        except FrameSourceError as error:
            self._source = None
            self.diagnostics.set("source", diag.ERROR, str(error))
            self.get_logger().error(str(error))
            self.finished.set()
            return
        self.diagnostics.set("source", diag.OK, f"streaming {self._source.description}")
        self._thread = threading.Thread(target=self._run, name="camera-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        assert self._source is not None
        try:
            while not self._stop.is_set():
                frame = self._source.read()
                if frame is None:
                    self.diagnostics.set("source", diag.WARN, "end of the video file")
                    break
                stamp = self.get_clock().now().to_msg()
                image = image_to_msg(frame.image, stamp, self.params.value.frame_id)
                info = CameraInfo(height=image.height, width=image.width)
                info.header = image.header
                self._image_pub.publish(image)
                self._info_pub.publish(info)
                self.frames += 1
        except FrameSourceError as error:
            self.diagnostics.set("source", diag.ERROR, str(error))
        finally:
            self.finished.set()

    def destroy_node(self) -> None:
        """Stop the reader thread (bounded by one frame), close the source, destroy the node."""
        self._stop.set()
        if self._source is not None:
            self._thread.join(timeout=5.0)
            self._source.close()
        super().destroy_node()


#: The node class of this module.
NODE = CameraNode


def main(args: list[str] | None = None) -> int:
    """Run the camera node alone."""
    return node_main(CameraNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
