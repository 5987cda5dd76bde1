"""The records of a strain-gauge sample source: what every gauge backend hands the node.

A leaf module (it imports nothing of the project) so that the generic source protocol
(:mod:`.gauge_source`) and each backend (:mod:`.adc_serial`, a DAQ, a test's toy) share the
records without importing each other.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class GaugeSettings:
    """What a gauge backend needs to open its device (the strain-gauge node's parameters).

    Attributes:
        port: Device path (serial port path or pyserial URL for ``serial``).
        baudrate: Line speed [baud] (serial backends).
    """

    port: str
    baudrate: int = 115200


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
