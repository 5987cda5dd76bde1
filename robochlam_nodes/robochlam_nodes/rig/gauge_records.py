"""The records of a strain-gauge sample source: what every gauge backend hands the node.

A leaf module (it imports only the settings' metadata) so that the generic source protocol
(:mod:`.gauge_source`) and each backend (:mod:`.adc_serial`, a DAQ, a test's toy) share the
records without importing each other.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from robochlam_nodes.settings import SettingError, param

#: The gauge backend of a device the virtual rig serves (the rig file's ``backend: virtual``).
VIRTUAL = "virtual"


@dataclass(frozen=True, slots=True)
class GaugeSettings:
    """The strain gauge's settings, described once (the rig file, the backend, the node).

    The rig file's ``strain_gauge`` section, what its backend opens, and the strain-gauge
    node's device parameters (same names).

    The backend's name is checked against ``rig.gauge_source.GAUGES`` where it is chosen (the
    rig file, the node, ``open_gauge``).

    Attributes:
        backend: A gauge backend of ``rig.gauge_source.GAUGES``, or ``virtual``.
        port: Device path (serial: port path or pyserial URL); the node reads the virtual
            rig's ADC when it is empty.
        baudrate: Line speed [baud] (serial backends), > 0.
        calibration_file: Gauge calibration YAML (docs/formats.md); the node takes the virtual
            rig's when it is empty.
    """

    backend: str = field(
        default="serial",
        metadata=param("gauge backend (rig.gauge_source.GAUGES); virtual: the virtual rig's ADC",
                       read_only=True),
    )
    port: str = field(
        default="", metadata=param("ADC device path; empty: the virtual rig's", read_only=True)
    )
    baudrate: int = field(
        default=115200, metadata=param("line speed [baud]", 300, 4_000_000, read_only=True)
    )
    calibration_file: str = field(
        default="",
        metadata=param("gauge calibration YAML; empty: the virtual rig's", read_only=True),
    )

    def __post_init__(self) -> None:
        if not self.baudrate > 0:
            raise SettingError("baudrate", f"must be > 0, got {self.baudrate}")
        if self.backend == VIRTUAL and self.port:
            raise SettingError("port", "names a device, but the virtual rig serves this gauge "
                                       f"(backend {VIRTUAL}): remove it or choose a backend")


@dataclass(frozen=True, slots=True)
class AdcSample:
    """One intact ADC sample.

    Attributes:
        seq: Sample counter (uint32).
        t_us: Device clock [us].
        voltage_v: Bridge-amplifier output [V].
    """

    seq: int
    t_us: int
    voltage_v: float

    @property
    def t_s(self) -> float:
        """Device time [s]."""
        return self.t_us * 1e-6


@dataclass(frozen=True, slots=True)
class AdcStats:
    """Counters of the ADC parser since it was created.

    Attributes:
        bytes_received: Bytes fed.
        samples: Intact samples yielded.
        garbage_lines: Lines rejected (bad format, bad checksum, overlong).
        partial_lines: Unterminated lines discarded at a disconnect.
        gaps: Sequence discontinuities seen (each may span several samples).
        missing_samples: Samples the sequence numbers say were lost.
        duplicates: Repeated sequence numbers dropped.
        restarts: Sequence restarts (the device rebooted: seq went backwards).
    """

    bytes_received: int = 0
    samples: int = 0
    garbage_lines: int = 0
    partial_lines: int = 0
    gaps: int = 0
    missing_samples: int = 0
    duplicates: int = 0
    restarts: int = 0


class LinkState(enum.Enum):
    """State of the reader's link to the device."""

    CONNECTING = "connecting"
    CONNECTED = "connected"
    RECONNECTING = "reconnecting"
    STOPPED = "stopped"


# diagnostic_msgs/DiagnosticStatus levels
LEVEL_OK = 0
LEVEL_WARN = 1
LEVEL_ERROR = 2


@dataclass(frozen=True, slots=True)
class AdcStatus:
    """A snapshot of the reader for /diagnostics.

    Attributes:
        state: Link state.
        level: DiagnosticStatus level: OK connected and clean, WARN connected with stream
            damage (garbage, gaps) since the previous status, ERROR not connected.
        message: One line saying why.
        reconnects: Successful reopenings after a loss.
        last_error: The last port error ("" if none).
        buffered: Samples waiting to be drained.
        overflowed: Samples dropped because nobody drained the buffer.
        stats: Parser counters.
    """

    state: LinkState
    level: int
    message: str
    reconnects: int
    last_error: str
    buffered: int
    overflowed: int
    stats: AdcStats
