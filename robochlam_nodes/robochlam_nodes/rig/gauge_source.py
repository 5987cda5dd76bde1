"""The strain gauge's sample source, behind one small interface: a table of gauge backends.

The strain-gauge node speaks to a :class:`GaugeSource` only. A backend is one entry of
:data:`GAUGES` (``"name": "module:Class"``, imported when chosen), and the class is one of two
kinds:

* a line protocol of an ADC stream (a :class:`robochlam_nodes.rig.adc_serial.LineParser`: one
  line in, its sample out): the gauge is the reconnecting serial reader
  (:class:`~robochlam_nodes.rig.adc_serial.AdcStreamReader`) running that parser. ``serial``
  is the project's checksummed frame (:class:`~robochlam_nodes.rig.adc_serial.AdcFrameParser`:
  a microcontroller, or the virtual rig's pty); another line format is one parser class and one
  entry;
* a whole source (a DAQ, a load-cell amplifier): a class with a
  ``from_settings(GaugeSettings)`` constructor and the methods of the protocol below
  (``"daq": "robochlam_nodes.rig.gauge_daq:DaqGauge"``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from robochlam_nodes.rig.backends import backend_class, check_backend_setting
from robochlam_nodes.rig.errors import RigError
from robochlam_nodes.rig.gauge_records import VIRTUAL, AdcSample, AdcStatus, GaugeSettings

__all__ = ["GAUGES", "GaugeSettings", "GaugeSource", "GaugeSourceError", "check_gauge_backend",
           "open_gauge"]


class GaugeSourceError(RigError):
    """An unknown gauge backend or settings it cannot use."""


class GaugeSource(Protocol):
    """A stream of bridge-voltage samples, read on the source's own thread.

    ``start`` begins reading (a source that loses its device reconnects by itself),
    ``set_listener`` names a function the source calls on its thread as soon as new samples
    are ready (so they are published at once, not at the next timer tick) and says whether it
    will (a polled source returns False or None: the node drains it on a timer), ``drain``
    hands over the samples that arrived since the last call (in order, each
    :class:`~robochlam_nodes.rig.gauge_records.AdcSample`: device time and voltage [V]), ``status``
    is a snapshot for /diagnostics (:class:`~robochlam_nodes.rig.gauge_records.AdcStatus`), and
    ``stop`` ends the thread (bounded); a stopped source does not start again.
    """

    def set_listener(self, listener: Callable[[], None] | None) -> bool | None:
        """Call ``listener()`` on the source's thread whenever new samples can be drained.

        Returns True when the source will call it, False or None for a polled source.
        """

    def start(self) -> None:
        """Start reading (once)."""

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop reading, waiting at most ``timeout_s`` [s] for the thread (idempotent)."""

    def drain(self, max_samples: int | None = None) -> list[AdcSample]:
        """The samples received since the last drain (at most ``max_samples``), oldest first."""

    def status(self) -> AdcStatus:
        """The link state, a diagnostic level with its reason, and the counters."""


#: Gauge backends: name -> "module:Class" (a line parser, or a source with ``from_settings``).
GAUGES: dict[str, str] = {
    "serial": "robochlam_nodes.rig.adc_serial:AdcFrameParser",
}


def check_gauge_backend(name: str) -> None:
    """Raise ValueError unless ``name`` is a backend of :data:`GAUGES` or ``virtual``."""
    check_backend_setting(GAUGES, name, VIRTUAL)


def open_gauge(settings: GaugeSettings) -> GaugeSource:
    """A gauge source of ``settings.backend`` (not started: call ``start``).

    Raises:
        GaugeSourceError: For a backend not in :data:`GAUGES` (the message lists them), or one
            whose class is neither a line parser nor a source.
        ValueError: For settings the backend cannot use.
    """
    backend = settings.backend
    cls = backend_class(GAUGES, "gauge", backend, GaugeSourceError)
    source: GaugeSource
    if hasattr(cls, "from_settings"):
        source = cls.from_settings(settings)
    elif hasattr(cls, "parse_line"):
        from robochlam_nodes.rig.adc_serial import AdcStreamReader  # pyserial, when chosen

        source = AdcStreamReader.from_settings(settings, parser=cls())
    else:
        raise GaugeSourceError(f"gauge backend {backend!r} ({GAUGES[backend]}) has neither "
                               "from_settings (a source) nor parse_line (a line parser)")
    return source
