"""Backend tables: a gauge and a camera defined here, registered from here, chosen by name.

Each toy is one class and one table entry (``monkeypatch.setitem``): no module of the project
changes. They are selected through the calls the rig configuration and the nodes make
(``load_rig_config`` -> ``open_gauge`` / ``open_camera``, the nodes' parameter classes).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from robochlam_nodes.rig import camera_source, gauge_source
from robochlam_nodes.rig.camera_source import (
    CameraSettings,
    FrameSource,
    TimedFrame,
    open_camera,
)
from robochlam_nodes.rig.config import RigConfigError, load_rig_config
from robochlam_nodes.rig.errors import DeviceError, FrameSourceError
from robochlam_nodes.rig.gauge_records import AdcSample, AdcStats, AdcStatus, LinkState
from robochlam_nodes.rig.gauge_source import (
    GaugeSettings,
    GaugeSource,
    GaugeSourceError,
    open_gauge,
)

N_SAMPLES = 25
N_FRAMES = 4


class ToyGauge:
    """A load-cell amplifier that has a ramp of samples ready once started."""

    def __init__(self, port: str) -> None:
        self.port = port
        self._pending: list[AdcSample] = []
        self._state = LinkState.STOPPED
        self._started = False

    @classmethod
    def from_settings(cls, settings: GaugeSettings) -> ToyGauge:
        return cls(settings.port)

    def start(self) -> None:
        if self._started:
            raise DeviceError("started twice")
        self._started = True
        self._state = LinkState.CONNECTED
        self._pending = [AdcSample(seq=k, t_us=1000 * k, voltage_v=0.1 + 0.001 * k)
                         for k in range(N_SAMPLES)]

    def stop(self, timeout_s: float = 2.0) -> None:
        self._state = LinkState.STOPPED

    def set_listener(self, listener: Callable[[], None] | None) -> None:
        """A polled source: it never notifies (the node drains it on its timer)."""

    def drain(self, max_samples: int | None = None) -> list[AdcSample]:
        n = len(self._pending) if max_samples is None else max_samples
        out, self._pending = self._pending[:n], self._pending[n:]
        return out

    def status(self) -> AdcStatus:
        connected = self._state == LinkState.CONNECTED
        return AdcStatus(state=self._state, level=0 if connected else 2, message=self.port,
                         reconnects=0, last_error="", buffered=len(self._pending),
                         overflowed=0, stats=AdcStats(samples=N_SAMPLES))


class ToyCamera:
    """A camera that renders ``N_FRAMES`` frames whose pixels are their index."""

    def __init__(self, settings: CameraSettings) -> None:
        self.settings = settings
        self._index = 0

    @classmethod
    def from_settings(cls, settings: CameraSettings) -> ToyCamera:
        return cls(settings)

    @property
    def description(self) -> str:
        return f"toy camera {self.settings.source}"

    def read(self) -> TimedFrame | None:
        if self._index == N_FRAMES:
            return None
        frame = TimedFrame(12.5 + self._index / self.settings.fps,
                           np.full((6, 8), self._index, np.uint8), self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        self._index = N_FRAMES


@pytest.fixture
def toys(monkeypatch):
    monkeypatch.setitem(gauge_source.GAUGES, "toy", f"{__name__}:ToyGauge")
    monkeypatch.setitem(camera_source.CAMERAS, "toy", f"{__name__}:ToyCamera")


def _drain_all(gauge: GaugeSource) -> list[AdcSample]:
    gauge.start()
    try:
        return gauge.drain()
    finally:
        gauge.stop()


def test_a_gauge_registered_from_a_test_is_chosen_by_the_rig_file_and_delivers_samples(
        toys, tmp_path):
    config = tmp_path / "rig.yaml"
    config.write_text("strain_gauge: {backend: toy, port: amp0, baudrate: 9600}\n")
    section = load_rig_config(config).strain_gauge
    gauge = open_gauge(section)
    assert isinstance(gauge, ToyGauge) and gauge.port == "amp0"
    samples = _drain_all(gauge)
    assert [s.seq for s in samples] == list(range(N_SAMPLES))
    assert samples[-1].voltage_v == pytest.approx(0.124)
    assert gauge.status().state == LinkState.STOPPED


def test_the_strain_gauge_node_parameters_choose_a_registered_gauge(toys):
    from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeParams

    params = StrainGaugeParams(gauge=GaugeSettings(backend="toy", port="amp1"))
    gauge = open_gauge(params.gauge_settings())
    assert isinstance(gauge, ToyGauge) and gauge.port == "amp1"
    assert len(_drain_all(gauge)) == N_SAMPLES
    # The virtual rig's ADC is read by the serial backend; any other backend stays chosen.
    virtual = StrainGaugeParams(gauge=GaugeSettings(backend="virtual")).gauge_settings("/rig")
    assert virtual.backend == "serial" and virtual.port.endswith("-rig/adc")
    toy = StrainGaugeParams(gauge=GaugeSettings(backend="toy")).gauge_settings("/rig")
    assert toy.backend == "toy" and toy.port == virtual.port


def test_a_camera_registered_from_a_test_is_chosen_by_the_rig_file_and_delivers_frames(
        toys, tmp_path):
    config = tmp_path / "rig.yaml"
    config.write_text("camera: {backend: toy, source: bench.cam, width: 8, height: 6, fps: 4}\n")
    section = load_rig_config(config).camera
    source: FrameSource = open_camera(section)
    assert isinstance(source, ToyCamera)
    assert source.settings.source == str(tmp_path / "bench.cam")
    frames = list(iter(source.read, None))
    assert [f.frame_index for f in frames] == list(range(N_FRAMES))
    assert [int(f.image[0, 0]) for f in frames] == list(range(N_FRAMES))
    assert [f.t_s for f in frames[:2]] == [12.5, 12.75]


def test_the_camera_node_parameters_choose_a_registered_camera(toys):
    from robochlam_nodes.nodes.camera_node import CameraParams

    source = open_camera(CameraParams(CameraSettings(backend="toy", source="cam0", fps=1.0,
                                                     mono=False)).camera)
    assert isinstance(source, ToyCamera)
    assert source.settings.source == "cam0" and source.settings.mono is False
    assert len(list(iter(source.read, None))) == N_FRAMES


def test_without_a_backend_the_camera_node_keeps_choosing_by_source():

    assert CameraSettings(source="/dev/video3").camera_backend() == "v4l2"
    assert CameraSettings(source="2").camera_backend() == "v4l2"
    assert CameraSettings(source="/data/run.avi").camera_backend() == "file"


def test_an_unknown_gauge_backend_names_the_registered_ones(toys, tmp_path):
    with pytest.raises(GaugeSourceError, match=r"unknown gauge backend 'daq'; registered: "
                                               r"serial, toy"):
        open_gauge(GaugeSettings(backend="daq", port="/dev/null"))
    config = tmp_path / "rig.yaml"
    config.write_text("strain_gauge: {backend: daq, port: /dev/ttyUSB0}\n")
    with pytest.raises(RigConfigError, match=r"strain_gauge.backend must be one of serial, toy, "
                                             r"virtual, got 'daq'"):
        load_rig_config(config)
    from robochlam_nodes.nodes.strain_gauge_node import StrainGaugeParams

    with pytest.raises(ValueError, match=r"one of serial, toy, virtual, got 'daq'"):
        StrainGaugeParams(gauge=GaugeSettings(backend="daq"))


def test_an_unknown_camera_backend_names_the_registered_ones(toys, tmp_path):
    with pytest.raises(ValueError, match=r"backend must be one of file, toy, v4l2, virtual or "
                                         r"empty, got 'gige'"):
        CameraSettings(backend="gige", source="cam0")
    config = tmp_path / "rig.yaml"
    config.write_text("camera: {backend: gige, source: cam0}\n")
    with pytest.raises(RigConfigError, match=r"camera.backend must be one of file, toy, v4l2, "
                                             r"virtual or empty, got 'gige'"):
        load_rig_config(config)


def test_a_table_entry_that_names_no_class_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(gauge_source.GAUGES, "broken", f"{__name__}:NoSuchGauge")
    with pytest.raises(GaugeSourceError, match=r"gauge backend 'broken' .* cannot be loaded"):
        open_gauge(GaugeSettings(backend="broken", port="/dev/null"))


def test_the_project_entries_open_the_project_backends(tmp_path):
    from robochlam_nodes.rig.adc_serial import AdcStreamReader

    reader = open_gauge(GaugeSettings(port=str(tmp_path / "adc"), baudrate=9600))
    assert isinstance(reader, AdcStreamReader)
    with pytest.raises(FrameSourceError, match=r"video file .*none\.avi does not exist"):
        open_camera(CameraSettings(backend="file", source=str(tmp_path / "none.avi")))
