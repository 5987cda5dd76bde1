"""The strain gauge's sample source, behind one small interface: a table of gauge backends.

The strain-gauge node speaks to a :class:`GaugeSource` only. A backend is one entry of
:data:`GAUGES` (``"name": "module:Class"``, imported when chosen); the class has a
``from_settings(GaugeSettings)`` constructor and the methods of the protocol below. ``serial``
is the project's ADC stream (:class:`robochlam_nodes.rig.adc_serial.AdcStreamReader`: a
microcontroller, or the virtual rig's pty); a DAQ or a load-cell amplifier is one more class
and one more entry (``"daq": "robochlam_nodes.rig.gauge_daq:DaqGauge"``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from robochlam_nodes.rig.backends import open_backend
from robochlam_nodes.rig.errors import RigError

if TYPE_CHECKING:
    from robochlam_nodes.rig.adc_serial import AdcSample, AdcStatus


class GaugeSourceError(RigError):
    """An unknown gauge backend or settings it cannot use."""


class GaugeSource(Protocol):
    """A stream of bridge-voltage samples, read on the source's own thread.

    ``start`` begins reading (a source that loses its device reconnects by itself),
    ``set_listener`` names a function the source calls on its thread as soon as new samples
    are ready (so they are published at once, not at the next timer tick), ``drain``
    hands over the samples that arrived since the last call (in order, each
    :class:`~robochlam_nodes.rig.adc_serial.AdcSample`: device time and voltage [V]), ``status``
    is a snapshot for /diagnostics (:class:`~robochlam_nodes.rig.adc_serial.AdcStatus`), and
    ``stop`` ends the thread (bounded); a stopped source does not start again.
    """

    def set_listener(self, listener: Callable[[], None] | None) -> None:
        """Call ``listener()`` on the source's thread whenever new samples can be drained."""

    def start(self) -> None:
        """Start reading (once)."""

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop reading, waiting at most ``timeout_s`` [s] for the thread (idempotent)."""

    def drain(self, max_samples: int | None = None) -> list[AdcSample]:
        """The samples received since the last drain (at most ``max_samples``), oldest first."""

    def status(self) -> AdcStatus:
        """The link state, a diagnostic level with its reason, and the counters."""


@dataclass(frozen=True, slots=True)
class GaugeSettings:
    """What a gauge backend needs to open its device (the strain-gauge node's parameters).

    Attributes:
        port: Device path (serial port path or pyserial URL for ``serial``).
        baudrate: Line speed [baud] (serial backends).
    """

    port: str
    baudrate: int = 115200


#: Gauge backends: name -> "module:Class" (the class has ``from_settings``).
GAUGES: dict[str, str] = {
    "serial": "robochlam_nodes.rig.adc_serial:AdcStreamReader",
}


def open_gauge(backend: str, settings: GaugeSettings) -> GaugeSource:
    """A gauge source of ``backend`` (not started: call ``start``).

    Raises:
        GaugeSourceError: For a backend not in :data:`GAUGES` (the message lists them).
        ValueError: For settings the backend cannot use.
    """
    source: GaugeSource = open_backend(GAUGES, "gauge", backend, settings, GaugeSourceError)
    return source
