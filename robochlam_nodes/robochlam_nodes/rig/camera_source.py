"""Camera frame sources: a video file or a V4L2 device through cv2.VideoCapture.

Both are pull objects (``read()``) and iterables of :class:`TimedFrame` ``(t_s, image, index)``
sharing one code path (:class:`CaptureSource`); they differ in where the timestamp comes from:

* :class:`VideoFileSource`: ``t_s = index / fps`` from the file's frame rate (continuous
  across loops), optionally paced to real time with an explicit clock and sleep function;
* :class:`V4L2Source`: ``t_s`` = the given clock when the frame was grabbed (a node passes its
  ROS clock).

Images are bgr8 (H, W, 3) uint8, or mono8 (H, W) uint8 with ``mono=True``.

The camera node and the rig configuration speak to a :class:`FrameSource` only, chosen by name
from :data:`CAMERAS` (``"name": "module:Class"``, imported when chosen; the class has a
``from_settings(CameraSettings)`` constructor). A camera with its own SDK is one more class and
one more entry.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import NamedTuple, Protocol

import cv2
import numpy as np

from robochlam_nodes.rig.backends import check_backend_setting, open_backend
from robochlam_nodes.rig.errors import FrameSourceError
from robochlam_nodes.settings import SettingError, param


class TimedFrame(NamedTuple):
    """One frame: time [s], image (bgr8 or mono8), frame number since the source opened."""

    t_s: float
    image: np.ndarray
    frame_index: int


class CameraSourceError(FrameSourceError):
    """An unknown camera backend (the message lists the registered ones)."""


class FrameSource(Protocol):
    """A pull source of timed frames (what the camera node reads on its thread)."""

    @property
    def description(self) -> str:
        """What this source reads (for messages and /diagnostics)."""

    def read(self) -> TimedFrame | None:
        """The next frame (blocking), or None at the end of the stream.

        Raises:
            FrameSourceError: When the source is closed or a frame cannot be read.
        """

    def close(self) -> None:
        """Release the device or file (idempotent)."""


#: The camera backend of a camera the virtual rig renders (the rig file's ``backend: virtual``).
VIRTUAL = "virtual"


@dataclass(frozen=True, slots=True)
class CameraSettings:
    """The camera's settings, described once (the rig file, the backend, the node).

    The rig file's ``camera`` section, what a camera backend opens, and the camera node's
    source parameters (same names).

    Attributes:
        backend: A camera backend of :data:`CAMERAS`, ``virtual`` (the virtual rig renders), or
            empty: v4l2 for a /dev path or an index, else file.
        source: V4L2 device path or index as text ("2": /dev/video2), or a video file.
        width: Requested width [px] (v4l2; 0: the driver's).
        height: Requested height [px] (v4l2; 0: the driver's).
        fps: Requested (v4l2) or assumed (a file without a rate) frame rate [1/s] (0: the
            source's).
        mono: Deliver mono8 instead of bgr8.
        loop: Restart a file at its end.
        realtime: Pace a file at its frame rate.
        rate_factor: File playback speed (1: real time).
        calibration_file: Tail calibration YAML (docs/formats.md; empty: none).
        camera_info_file: Camera calibration YAML as ROS camera_calibration writes it (empty:
            none; camera_info then holds the image size only).
    """

    backend: str = field(
        default="",
        metadata=param("camera backend (rig.camera_source.CAMERAS); empty: v4l2 for a /dev path "
                       "or an index, else file", read_only=True),
    )
    source: str = field(
        default="/dev/video0",
        metadata=param("V4L2 device path or index, or a video file", read_only=True),
    )
    width: int = field(
        default=0, metadata=param("V4L2 width [px]; 0: the driver's", 0, 100_000, read_only=True)
    )
    height: int = field(
        default=0, metadata=param("V4L2 height [px]; 0: the driver's", 0, 100_000, read_only=True)
    )
    fps: float = field(
        default=0.0,
        metadata=param("V4L2 rate, or a file's if it has none [1/s]; 0: the source's",
                       0.0, 1000.0, read_only=True),
    )
    mono: bool = field(default=True, metadata=param("publish mono8 (else bgr8)", read_only=True))
    loop: bool = field(default=False, metadata=param("restart a file at its end", read_only=True))
    realtime: bool = field(
        default=True, metadata=param("pace a file at its frame rate", read_only=True)
    )
    rate_factor: float = field(
        default=1.0,
        metadata=param("file playback speed (1: real time)", 0.01, 100.0, read_only=True),
    )
    calibration_file: str = field(
        default="", metadata=param("tail calibration YAML; empty: none", read_only=True)
    )
    camera_info_file: str = field(
        default="",
        metadata=param("camera calibration YAML (ROS camera_calibration); empty: none",
                       read_only=True),
    )

    def __post_init__(self) -> None:
        check_backend_setting(CAMERAS, self.backend, VIRTUAL, empty=True)
        for key in ("width", "height", "fps"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise SettingError(key, f"must be >= 0, got {value}")
        if not (math.isfinite(self.rate_factor) and self.rate_factor > 0):
            raise SettingError("rate_factor", f"must be > 0, got {self.rate_factor}")

    def camera_backend(self) -> str:
        """The backend to open: ``backend``, or v4l2 for a /dev path or an index, else file."""
        if self.backend:
            return self.backend
        return "v4l2" if self.source.isdigit() or self.source.startswith("/dev/") else "file"


class CaptureSource:
    """A cv2.VideoCapture wrapped as a frame source (the shared code path).

    Args:
        capture: An opened capture.
        description: What the capture is (for messages).
        mono: Convert frames to mono8.

    Raises:
        FrameSourceError: When the capture is not open.
    """

    def __init__(self, capture: cv2.VideoCapture, description: str, *, mono: bool = False
                 ) -> None:
        if not capture.isOpened():
            capture.release()
            raise FrameSourceError(f"cannot open {description}")
        self._capture = capture
        self._description = description
        self._mono = mono
        self._index = 0
        self._closed = False

    def __enter__(self) -> CaptureSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __iter__(self) -> Iterator[TimedFrame]:
        while True:
            frame = self.read()
            if frame is None:
                return
            yield frame

    @property
    def description(self) -> str:
        """What this source reads."""
        return self._description

    @property
    def fps(self) -> float:
        """Frame rate the capture reports [1/s] (0 when unknown)."""
        fps = float(self._capture.get(cv2.CAP_PROP_FPS))
        return fps if math.isfinite(fps) and fps > 0.0 else 0.0

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) [px] the capture reports."""
        return (int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)),
                int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))

    def close(self) -> None:
        """Release the capture (idempotent)."""
        if not self._closed:
            self._closed = True
            self._capture.release()

    def _grab(self) -> bool:
        return bool(self._capture.grab())

    def _timestamp(self, index: int) -> float:
        raise NotImplementedError

    def _at_end(self) -> bool:
        """Called when a grab fails: True ends the stream, False retries once (loop)."""
        return True

    def read(self) -> TimedFrame | None:
        """The next frame, or None at the end of the stream.

        Raises:
            FrameSourceError: When the source is closed or a grabbed frame cannot be decoded.
        """
        if self._closed:
            raise FrameSourceError(f"{self._description} is closed")
        if not self._grab():
            if self._at_end() or not self._grab():
                return None
        t_s = self._timestamp(self._index)
        ok, image = self._capture.retrieve()
        if not ok or image is None:
            raise FrameSourceError(f"{self._description}: frame {self._index} cannot be decoded")
        if self._mono and image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        frame = TimedFrame(t_s, np.ascontiguousarray(image), self._index)
        self._index += 1
        return frame


class VideoFileSource(CaptureSource):
    """Frames of a video file with timestamps from its frame rate.

    Args:
        path: The video file.
        loop: Restart at the first frame at the end (timestamps keep increasing).
        realtime: Pace `read` so that frame k is returned at ``t_first + k / fps`` of ``clock``;
            False returns frames as fast as they decode (tests, offline runs).
        mono: Convert to mono8.
        fps: Frame rate to use when the file does not state one [1/s].
        clock: Monotonic clock [s] for pacing.
        sleep: Sleep function [s] for pacing.

    Raises:
        FrameSourceError: When the file is missing, cannot be decoded, or has no frame rate.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        loop: bool = False,
        realtime: bool = True,
        mono: bool = False,
        fps: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        path = Path(path)
        if not path.is_file():
            raise FrameSourceError(f"video file {path} does not exist")
        super().__init__(cv2.VideoCapture(str(path)), f"video file {path}", mono=mono)
        rate = self.fps if fps is None else float(fps)
        if not (math.isfinite(rate) and rate > 0.0):
            self.close()
            raise FrameSourceError(f"video file {path} states no frame rate; pass fps")
        self._rate = rate
        self._loop = loop
        self._realtime = realtime
        self._clock = clock
        self._sleep = sleep
        self._t_first: float | None = None
        self.loops = 0

    @classmethod
    def from_settings(cls, settings: CameraSettings) -> VideoFileSource:
        """The source of the ``file`` camera backend (``CAMERAS``), paced at ``rate_factor``."""
        factor = settings.rate_factor

        def clock() -> float:
            return time.monotonic() * factor

        def sleep(seconds: float) -> None:
            time.sleep(seconds / factor)

        return cls(Path(settings.source), loop=settings.loop, realtime=settings.realtime,
                   mono=settings.mono, fps=settings.fps or None, clock=clock, sleep=sleep)

    @property
    def frame_rate(self) -> float:
        """Frame rate used for the timestamps [1/s]."""
        return self._rate

    def _at_end(self) -> bool:
        if not self._loop or self._index == 0:
            return True
        self._capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
        self.loops += 1
        return False

    def _timestamp(self, index: int) -> float:
        t_s = index / self._rate
        if self._realtime:
            now = self._clock()
            if self._t_first is None:
                self._t_first = now
            wait = self._t_first + t_s - now
            if wait > 0.0:
                self._sleep(wait)
        return t_s


class V4L2Source(CaptureSource):
    """Frames of a V4L2 camera (``/dev/videoN`` or its index) stamped by ``clock`` at grab.

    Args:
        device: Device index or path.
        width: Requested width [px] (None keeps the driver's).
        height: Requested height [px].
        fps: Requested frame rate [1/s].
        mono: Convert to mono8.
        clock: Clock [s] for the timestamps (a node passes its ROS clock).
        open_capture: Capture factory ``(device, api) -> VideoCapture`` (cv2.VideoCapture).

    Raises:
        FrameSourceError: When the device does not open (missing, busy, no permission).
    """

    def __init__(
        self,
        device: int | str,
        *,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        mono: bool = False,
        clock: Callable[[], float] = time.time,
        open_capture: Callable[..., cv2.VideoCapture] = cv2.VideoCapture,
    ) -> None:
        name = f"/dev/video{device}" if isinstance(device, int) else str(device)
        description = (f"V4L2 device {name} (is it present, free, and readable by this user? "
                       "check ls -l /dev/video*)")
        super().__init__(open_capture(device, cv2.CAP_V4L2), description, mono=mono)
        for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width),
                            (cv2.CAP_PROP_FRAME_HEIGHT, height), (cv2.CAP_PROP_FPS, fps)):
            if value is not None:
                self._capture.set(prop, float(value))
        self._clock = clock

    @classmethod
    def from_settings(cls, settings: CameraSettings) -> V4L2Source:
        """The source of the ``v4l2`` camera backend (``CAMERAS``); "2" means /dev/video2."""
        device: int | str = int(settings.source) if settings.source.isdigit() else settings.source
        return cls(device, width=settings.width or None, height=settings.height or None,
                   fps=settings.fps or None, mono=settings.mono,
                   clock=time.time)

    def _timestamp(self, index: int) -> float:
        return float(self._clock())


#: Camera backends: name -> "module:Class" (the class has ``from_settings``).
CAMERAS: dict[str, str] = {
    "v4l2": "robochlam_nodes.rig.camera_source:V4L2Source",
    "file": "robochlam_nodes.rig.camera_source:VideoFileSource",
}


def open_camera(settings: CameraSettings) -> FrameSource:
    """Open the frame source of ``settings`` (its backend, or the one its source implies).

    Raises:
        CameraSourceError: For a backend not in :data:`CAMERAS` (the message lists them).
        FrameSourceError: When the source does not open.
    """
    backend = settings.camera_backend()
    if backend == VIRTUAL:
        raise CameraSourceError("the virtual camera has no frame source: the virtual rig renders")
    source: FrameSource = open_backend(CAMERAS, "camera", backend, settings, CameraSourceError)
    return source
