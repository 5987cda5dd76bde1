"""Frame sources: a video file written here (MJPG .avi) and the V4L2 class's shared code path."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robochlam_nodes.rig.camera_source import TimedFrame, V4L2Source, VideoFileSource
from robochlam_nodes.rig.errors import FrameSourceError

N_FRAMES = 8


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    assert writer.isOpened()
    for k in range(N_FRAMES):
        writer.write(np.full((48, 64, 3), 20 + 25 * k, np.uint8))
    writer.release()
    return path


def _level(frame: TimedFrame) -> int:
    return round((float(np.mean(frame.image)) - 20) / 25)


def test_file_source_yields_every_frame_with_fps_timestamps(video):
    with VideoFileSource(video, realtime=False) as src:
        assert src.frame_rate == pytest.approx(30.0)
        assert src.frame_size == (64, 48)
        frames = list(src)
    assert [f.frame_index for f in frames] == list(range(N_FRAMES))
    assert [_level(f) for f in frames] == list(range(N_FRAMES))
    assert np.allclose([f.t_s for f in frames], np.arange(N_FRAMES) / 30.0)
    assert frames[0].image.shape == (48, 64, 3) and frames[0].image.dtype == np.uint8


def test_file_source_loops_with_increasing_timestamps_and_mono(video):
    with VideoFileSource(video, loop=True, realtime=False, mono=True) as src:
        frames = [src.read() for _ in range(2 * N_FRAMES + 3)]
        assert src.loops == 2
    assert frames[0].image.ndim == 2
    assert [_level(f) for f in frames[N_FRAMES : N_FRAMES + 3]] == [0, 1, 2]
    assert np.all(np.diff([f.t_s for f in frames]) == pytest.approx(1 / 30.0))


def test_file_source_paces_to_real_time_with_the_given_clock(video):
    now = [10.0]
    waits = []

    def sleep(dt):
        waits.append(dt)
        now[0] += dt

    with VideoFileSource(video, clock=lambda: now[0], sleep=sleep) as src:
        src.read()
        now[0] += 0.01
        src.read()
        src.read()
    assert waits == pytest.approx([1 / 30 - 0.01, 1 / 30])


def test_missing_file_and_closed_source_raise(tmp_path, video):
    with pytest.raises(FrameSourceError, match="does not exist"):
        VideoFileSource(tmp_path / "nope.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(FrameSourceError, match="cannot open"):
        VideoFileSource(tmp_path / "junk.avi")
    src = VideoFileSource(video, realtime=False)
    src.close()
    with pytest.raises(FrameSourceError, match="closed"):
        src.read()


def test_v4l2_source_reports_a_device_that_does_not_open(tmp_path):
    with pytest.raises(FrameSourceError, match=r"V4L2 device .*no-camera.*readable"):
        V4L2Source(str(tmp_path / "no-camera"))


def test_v4l2_source_shares_the_code_path_and_stamps_with_its_clock(video):
    ticks = iter([100.0, 100.5, 101.0])
    opened = []

    def open_capture(device, api):
        opened.append((device, api))
        return cv2.VideoCapture(str(video))

    with V4L2Source(3, mono=True, clock=lambda: next(ticks), open_capture=open_capture) as src:
        frames = [src.read() for _ in range(3)]
    assert opened == [(3, cv2.CAP_V4L2)]
    assert [f.t_s for f in frames] == [100.0, 100.5, 101.0]
    assert frames[2].image.ndim == 2 and _level(frames[2]) == 2
