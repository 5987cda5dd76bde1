"""Camera node: camera/image_raw and camera/camera_info from a real camera or a file.

Sources (``backend`` of ``robochlam_nodes.rig.camera_source.CAMERAS``; empty: chosen from
``source``): a V4L2 device (``source: /dev/video0`` or an index such as ``0``; ``width``,
``height``, ``fps`` requested from the driver) or a video file (``source: /path/run.avi``),
which can loop and can run faster than real time (``rate_factor``).
Frames are mono8 or bgr8 (``mono``), stamped with the ROS clock when they are grabbed. A reader
thread does the blocking reads, so the executor is never blocked; the node reports the frame
rate, dropped frames and the end of a file on /diagnostics.

Calibrations: ``calibration_file`` (the tail calibration, docs/formats.md) is published latched on
camera/tail_calibration (robochlam_msgs/TailCalibration) for the tracker; ``camera_info_file``
(the YAML that ROS camera_calibration writes) fills camera/camera_info (K, D, R, P). /tf_static
gets swimmer_body -> tail_base, and tail_base -> camera with both files (``rig_frames``).

A lifecycle node (``robochlam_nodes.ros.lifecycle``): configure opens the source and reads the
calibrations, activate starts the reader thread, deactivate stops it, cleanup closes the source.
On the virtual rig the virtual rig node publishes these topics instead.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import CameraInfo, Image
from tf2_msgs.msg import TFMessage

from robochlam_msgs.msg import TailCalibration as TailCalibrationMsg
from robochlam_nodes.nodes import NAMESPACE
from robochlam_nodes.rig.camera_source import VIRTUAL, CameraSettings, FrameSource, open_camera
from robochlam_nodes.rig.errors import FrameSourceError
from robochlam_nodes.ros import diagnostics as diag
from robochlam_nodes.ros import topics
from robochlam_nodes.ros.cdr import pack_image
from robochlam_nodes.ros.convert import (
    calibration_to_msg,
    intrinsics_to_camera_info,
    rig_frames,
)
from robochlam_nodes.ros.lifecycle import FAILURE, SUCCESS, ManagedNode
from robochlam_nodes.ros.node_process import node_main
from robochlam_nodes.ros.params import ParameterBinding, param
from robochlam_nodes.ros.qos import create_publisher
from robochlam_nodes.vision.calibration import (
    CameraIntrinsics,
    TailCalibration,
    load_calibration,
    load_camera_intrinsics,
)
from robochlam_nodes.vision.errors import CalibrationError


@dataclass(frozen=True, slots=True)
class CameraParams:
    """Parameters of the camera node."""

    camera: CameraSettings = field(default_factory=CameraSettings)
    frame_id: str = field(default="camera", metadata=param("frame of the images", read_only=True))
    activate_at_start: bool = field(
        default=True,
        metadata=param("configure and activate by itself (else: lifecycle services)",
                       read_only=True),
    )
    retry_s: float = field(
        default=1.0,
        metadata=param("retry period of a failed configure [s]", 0.05, 60.0, read_only=True),
    )

    def __post_init__(self) -> None:
        if self.camera.backend == VIRTUAL:
            raise ValueError("backend virtual: the virtual rig renders the frames, this node has "
                             "no source (choose a backend of rig.camera_source.CAMERAS)")


class CameraNode(ManagedNode):
    """Publishes frames of one camera source, its camera info, tail calibration and frames."""

    def __init__(self, **kwargs) -> None:
        super().__init__("camera", namespace=NAMESPACE, **kwargs)
        self.params = ParameterBinding(self, CameraParams)
        p = self.params.value
        self.diagnostics = diag.Diagnostics(self, hardware_id=p.camera.source)
        self.diagnostics.set("source", diag.WARN, "unconfigured")
        self._image_pub = create_publisher(
            self, Image, topics.IMAGE_RAW.name, topics.IMAGE_RAW.qos()
        )
        self._info_pub = create_publisher(
            self, CameraInfo, topics.CAMERA_INFO.name, topics.CAMERA_INFO.qos()
        )
        self._calibration_pub = create_publisher(
            self, TailCalibrationMsg, topics.TAIL_CALIBRATION.name, topics.TAIL_CALIBRATION.qos()
        )
        self._tf_pub = create_publisher(
            self, TFMessage, topics.TF_STATIC.name, topics.TF_STATIC.qos()
        )
        self.frames = 0
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._source: FrameSource | None = None
        self._thread: threading.Thread | None = None
        self.intrinsics: CameraIntrinsics | None = None
        self.calibration: TailCalibration | None = None
        if p.activate_at_start:
            self.bring_up(p.retry_s)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read the calibrations, publish them (latched), open the source."""
        p = self.params.value
        try:
            camera = p.camera
            self.calibration = (
                load_calibration(camera.calibration_file) if camera.calibration_file else None
            )
            self.intrinsics = (
                load_camera_intrinsics(camera.camera_info_file) if camera.camera_info_file
                else None
            )
        except CalibrationError as error:
            return self._failed(str(error))
        try:
            self._source = open_camera(p.camera)
        except FrameSourceError as error:
            return self._failed(str(error))
        stamp = self.get_clock().now().to_msg()
        if self.calibration is not None:
            self._calibration_pub.publish(calibration_to_msg(self.calibration, stamp, p.frame_id))
        # Without both calibrations the camera's pose is unknown: swimmer_body -> tail_base only.
        self._tf_pub.publish(rig_frames(self.calibration, self.intrinsics, stamp, p.frame_id))
        self.diagnostics.set("source", diag.OK, f"opened {self._source.description}",
                             tail_calibration=bool(self.calibration),
                             camera_info=bool(self.intrinsics))
        return SUCCESS

    def _failed(self, reason: str) -> TransitionCallbackReturn:
        self.diagnostics.set("source", diag.ERROR, reason)
        self.get_logger().error(reason)
        self.finished.set()
        return FAILURE

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the reader thread."""
        assert self._source is not None
        self._stop.clear()
        self.finished.clear()
        self._thread = threading.Thread(target=self._run, name="camera-reader", daemon=True)
        self._thread.start()
        self.diagnostics.set("source", diag.OK, f"streaming {self._source.description}")
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the reader thread (bounded by one frame)."""
        self._join()
        self.diagnostics.set("source", diag.OK, "inactive")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the source."""
        if self._source is not None:
            self._source.close()
            self._source = None
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop reading and close the source."""
        self._join()
        return self.on_cleanup(state)

    def _join(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        assert self._source is not None
        p = self.params.value
        try:
            while not self._stop.is_set():
                frame = self._source.read()
                if frame is None:
                    self.diagnostics.set("source", diag.WARN, "end of the video file")
                    break
                stamp = self.get_clock().now().to_msg()
                image = pack_image(frame.image, (stamp.sec, stamp.nanosec), p.frame_id)
                height, width = frame.image.shape[:2]
                if self.intrinsics is not None:
                    info = intrinsics_to_camera_info(self.intrinsics, stamp, p.frame_id)
                    if (info.width, info.height) != (width, height):
                        self.diagnostics.count("frames_not_matching_camera_info")
                else:
                    info = CameraInfo(height=height, width=width)
                    info.header.stamp, info.header.frame_id = stamp, p.frame_id
                self._image_pub.publish(image)
                self._info_pub.publish(info)
                self.frames += 1
        except FrameSourceError as error:
            self.diagnostics.set("source", diag.ERROR, str(error))
        finally:
            self.finished.set()

    def destroy_node(self) -> None:
        """Stop the reader thread (bounded by one frame), close the source, destroy the node."""
        self._join()
        if self._source is not None:
            self._source.close()
            self._source = None
        super().destroy_node()


#: The node class of this module.
NODE = CameraNode


def main(args: list[str] | None = None) -> int:
    """Run the camera node alone."""
    return node_main(CameraNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
