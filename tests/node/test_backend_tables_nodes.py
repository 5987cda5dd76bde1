"""The strain-gauge and camera nodes run a gauge and a camera registered from this test.

Each toy is one class here and one table entry (``monkeypatch.setitem``); the nodes choose it
by their ``backend`` parameter, with no module of the project changed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

from robochlam_msgs.msg import StrainGauge
from robochlam_nodes.nodes.camera_node import CameraNode
from robochlam_nodes.nodes.strain_gauge_node import BACKSTOP_RATE_HZ, StrainGaugeNode
from robochlam_nodes.rig import camera_source, gauge_source
from robochlam_nodes.rig.camera_source import CameraSettings, TimedFrame
from robochlam_nodes.rig.gauge_records import AdcSample, AdcStats, AdcStatus, LinkState
from robochlam_nodes.rig.gauge_source import GaugeSettings
from robochlam_nodes.ros.convert import msg_to_image

DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
DEEP_BEST_EFFORT = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
VOLTS = [0.2 + 0.01 * k for k in range(40)]


class DaqGauge:
    """A DAQ card whose buffer holds ``VOLTS`` once started."""

    opened: ClassVar[list[str]] = []

    def __init__(self, port: str) -> None:
        DaqGauge.opened.append(port)
        self._pending: list[AdcSample] = []
        self._state = LinkState.STOPPED

    @classmethod
    def from_settings(cls, settings: GaugeSettings) -> DaqGauge:
        return cls(settings.port)

    def start(self) -> None:
        self._state = LinkState.CONNECTED
        self._pending = [AdcSample(k, 500 * k, v) for k, v in enumerate(VOLTS)]

    def stop(self, timeout_s: float = 2.0) -> None:
        self._state = LinkState.STOPPED

    def set_listener(self, listener: Callable[[], None] | None) -> bool:
        """A polled source: it never notifies (the node drains it on its timer)."""
        return False

    def drain(self, max_samples: int | None = None) -> list[AdcSample]:
        out, self._pending = self._pending[:7], self._pending[7:]  # a few per call, in order
        return out

    def status(self) -> AdcStatus:
        return AdcStatus(self._state, 0, "daq", 0, "", len(self._pending), 0, AdcStats())


class NotifyingGauge(DaqGauge):
    """A source with a thread of its own: it names the listener the node must be told of."""

    listener: Callable[[], None] | None = None

    def set_listener(self, listener: Callable[[], None] | None) -> bool:
        NotifyingGauge.listener = listener
        return True


class GigECamera:
    """A camera SDK's frames: ``n`` gradients, then the end of the stream."""

    def __init__(self, settings: CameraSettings, n: int = 5) -> None:
        self.settings = settings
        self._n = n
        self._index = 0

    @classmethod
    def from_settings(cls, settings: CameraSettings) -> GigECamera:
        return cls(settings)

    @property
    def description(self) -> str:
        return f"GigE camera {self.settings.source}"

    def read(self) -> TimedFrame | None:
        if self._index == self._n:
            return None
        image = np.full((self.settings.height, self.settings.width), 10 * self._index, np.uint8)
        self._index += 1
        return TimedFrame(float(self._index), image, self._index - 1)

    def close(self) -> None:
        self._index = self._n


def _bring_up_when_heard(ros, node, topic: str) -> None:
    """Configure and activate ``node`` once the collector of ``topic`` is matched."""
    ros.spin_until(lambda: node.count_subscribers(topic) >= 1, timeout_s=30,
                   what=f"a subscriber of {topic}")
    node.trigger_configure()
    node.trigger_activate()
    assert node.lifecycle_state == "active"


def test_the_strain_gauge_node_publishes_the_samples_of_a_gauge_registered_by_a_test(
        ros, monkeypatch):
    monkeypatch.setitem(gauge_source.GAUGES, "daq", f"{__name__}:DaqGauge")
    DaqGauge.opened.clear()
    readings = ros.collect(StrainGauge, "/robochlam/strain_gauge/reading", DEEP)
    node = ros.add(StrainGaugeNode(context=ros.context, parameter_overrides=[
        Parameter("backend", value="daq"),
        Parameter("port", value="daq0/ai0"),
        Parameter("reliable", value=True),
        Parameter("activate_at_start", value=False),
    ]))
    _bring_up_when_heard(ros, node, "/robochlam/strain_gauge/reading")
    ros.spin_until(lambda: len(readings) >= len(VOLTS), timeout_s=30, what="every DAQ sample")
    assert DaqGauge.opened == ["daq0/ai0"]
    assert isinstance(node.reader, DaqGauge)
    assert [r.voltage for r in readings] == VOLTS
    assert node.samples == len(VOLTS)


def test_a_notifying_gauge_has_its_samples_published_in_its_own_call_not_at_a_tick(
        ros, monkeypatch):
    monkeypatch.setitem(gauge_source.GAUGES, "notifying", f"{__name__}:NotifyingGauge")
    node = ros.add(StrainGaugeNode(context=ros.context, parameter_overrides=[
        Parameter("backend", value="notifying"),
        Parameter("port", value="daq0/ai1"),
        Parameter("drain_rate_hz", value=1.0),
    ]))
    ros.spin_until(lambda: NotifyingGauge.listener is not None and node.reader is not None,
                   timeout_s=30, what="the active gauge")
    ros.spin_until(lambda: node.lifecycle_state == "active", timeout_s=30, what="active")
    before = node.samples
    assert NotifyingGauge.listener is not None
    NotifyingGauge.listener()  # as the source's thread would, with no executor spin between
    assert node.samples > before


@pytest.mark.parametrize(("backend", "period_s"), [
    ("daq", 1.0 / 20.0),  # polled: drained at drain_rate_hz
    ("notifying", 1.0 / BACKSTOP_RATE_HZ),  # it publishes its samples itself: a backstop
])
def test_only_a_polled_gauge_is_drained_at_drain_rate_hz(ros, monkeypatch, backend, period_s):
    monkeypatch.setitem(gauge_source.GAUGES, backend,
                        f"{__name__}:{'DaqGauge' if backend == 'daq' else 'NotifyingGauge'}")
    node = ros.add(StrainGaugeNode(context=ros.context, parameter_overrides=[
        Parameter("backend", value=backend),
        Parameter("port", value="daq0/ai2"),
        Parameter("drain_rate_hz", value=20.0),
    ]))
    ros.spin_until(lambda: node.lifecycle_state == "active", timeout_s=30, what="active")
    drain = node._timers[0]
    assert drain.timer_period_ns == round(period_s * 1e9)


def test_the_camera_node_publishes_the_frames_of_a_camera_registered_by_a_test(
        ros, monkeypatch):
    monkeypatch.setitem(camera_source.CAMERAS, "gige", f"{__name__}:GigECamera")
    images = ros.collect(Image, "/robochlam/camera/image_raw", DEEP_BEST_EFFORT)
    node = ros.add(CameraNode(context=ros.context, parameter_overrides=[
        Parameter("backend", value="gige"),
        Parameter("source", value="cam-serial-1234"),
        Parameter("width", value=8),
        Parameter("height", value=6),
        Parameter("activate_at_start", value=False),
    ]))
    _bring_up_when_heard(ros, node, "/robochlam/camera/image_raw")
    ros.spin_until(node.finished.is_set, timeout_s=30, what="the end of the camera's stream")
    ros.spin_until(lambda: len(images) >= 5, timeout_s=10, what="every frame received")
    assert node.frames == 5
    assert [int(msg_to_image(m)[0, 0]) for m in images] == [0, 10, 20, 30, 40]
    assert (images[0].width, images[0].height) == (8, 6)
