"""Tail description: the filament and drag of a rig, from a YAML file or the paper's tail.

File format (docs/formats.md, ``--tail FILE``), SI units, exactly these keys:

* ``length_m``;
* ``stiffness_n_m2``, or ``youngs_modulus_pa`` with ``diameter_m``;
* ``xi_perp_pa_s`` and ``xi_par_pa_s``, or ``viscosity_pa_s`` with ``diameter_m`` and an
  optional ``wall_distance_m`` (near-wall drag of De Mestre & Russel; without it Cox's
  free-space drag). With the viscosity and the diameter the wire is known
  (:attr:`TailDescription.wire`): RFT's own model error can then be counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from robochlam_nodes.analysis.errors import TailDescriptionError
from robochlam_nodes.ehd.scene import Actuation, Drag, Filament, Scene, paper_scene

if TYPE_CHECKING:
    from robochlam_nodes.ehd.sbt import Wire

_KEYS = {
    "length_m",
    "stiffness_n_m2",
    "youngs_modulus_pa",
    "diameter_m",
    "xi_perp_pa_s",
    "xi_par_pa_s",
    "viscosity_pa_s",
    "wall_distance_m",
}


@dataclass(frozen=True, slots=True)
class TailDescription:
    """A tail and its fluid, without actuation.

    Attributes:
        filament: Length and bending stiffness.
        drag: Resistive-force coefficients.
        source: Where it came from (a file path, or "paper tail (default)").
        is_default: True when no description was given and the paper's tail is assumed.
        wire: Viscosity, diameter and wall of the wire when the description gives them (the
            drag then follows from them), else None.
    """

    filament: Filament
    drag: Drag
    source: str
    is_default: bool = False
    wire: Wire | None = None

    def scene(
        self, amplitude_rad: float, angular_frequency_rad_s: float, phase_rad: float = 0.0
    ) -> Scene:
        """The model scene of this tail under one sinusoidal actuation."""
        return self.scene_under(Actuation(amplitude_rad, angular_frequency_rad_s, phase_rad))

    def scene_under(self, actuation: Actuation) -> Scene:
        """The model scene of this tail under ``actuation`` (harmonics included)."""
        return Scene(self.filament, self.drag, actuation)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (SI)."""
        return {
            "length_m": self.filament.length_m,
            "stiffness_n_m2": self.filament.stiffness_n_m2,
            "xi_perp_pa_s": self.drag.xi_perp_pa_s,
            "xi_par_pa_s": self.drag.xi_par_pa_s,
            "source": self.source,
            "is_default": self.is_default,
        }


#: beta_1 L of the first clamped-free beam mode (cos b cosh b = -1).
_FIRST_MODE = 1.8751040687


def relaxation_time_s(tail: TailDescription) -> float:
    """The tail's slowest elastic relaxation time xi_perp L^4 / (A (beta_1 L)^4) [s].

    The decay time of the first clamped-free mode of a resistive-force filament at rest: after
    the motor stops, the tail still moves (and pulls on the gauge) for a few of these.
    """
    f = tail.filament
    return tail.drag.xi_perp_pa_s * f.length_m**4 / (f.stiffness_n_m2 * _FIRST_MODE**4)


def paper_tail() -> TailDescription:
    """The paper's 20 cm, 0.5 mm steel tail near one side wall (``ehd.scene.paper_scene``)."""
    scene = paper_scene()
    return TailDescription(scene.filament, scene.drag, "paper tail (default)", is_default=True)


def _number(data: dict[str, Any], key: str, source: str) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TailDescriptionError(f"{source}: {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise TailDescriptionError(f"{source}: {key} must be a finite number > 0, got {value}")
    return value


def tail_from_mapping(data: dict[str, Any], source: str = "tail description") -> TailDescription:
    """Build a description from the file's mapping (see the module docstring for the keys).

    Raises:
        TailDescriptionError: For unknown, missing, conflicting or out-of-range values.
    """
    if not isinstance(data, dict):
        raise TailDescriptionError(
            f"{source}: expected a mapping of keys, got {type(data).__name__}"
        )
    if unknown := sorted(set(data) - _KEYS):
        raise TailDescriptionError(
            f"{source}: unknown keys {', '.join(unknown)}; allowed: {', '.join(sorted(_KEYS))}"
        )
    has = {k for k in data if data[k] is not None}
    if "length_m" not in has:
        raise TailDescriptionError(f"{source}: length_m is required")
    length = _number(data, "length_m", source)
    wire = None
    try:
        if "stiffness_n_m2" in has:
            if "youngs_modulus_pa" in has:
                raise TailDescriptionError(
                    f"{source}: give stiffness_n_m2 or youngs_modulus_pa, not both"
                )
            filament = Filament(length, _number(data, "stiffness_n_m2", source))
        elif {"youngs_modulus_pa", "diameter_m"} <= has:
            filament = Filament.from_youngs_modulus(
                length,
                _number(data, "youngs_modulus_pa", source),
                _number(data, "diameter_m", source),
            )
        else:
            raise TailDescriptionError(
                f"{source}: give stiffness_n_m2, or youngs_modulus_pa with diameter_m"
            )
        if {"xi_perp_pa_s", "xi_par_pa_s"} <= has:
            if "viscosity_pa_s" in has:
                raise TailDescriptionError(
                    f"{source}: give xi_perp_pa_s and xi_par_pa_s, or viscosity_pa_s, not both"
                )
            drag = Drag(_number(data, "xi_perp_pa_s", source), _number(data, "xi_par_pa_s", source))
        elif {"viscosity_pa_s", "diameter_m"} <= has:
            from robochlam_nodes.ehd.sbt import Wire

            mu = _number(data, "viscosity_pa_s", source)
            d = _number(data, "diameter_m", source)
            if "wall_distance_m" in has:
                h = _number(data, "wall_distance_m", source)
                drag = Drag.near_wall(mu, d, h)
                wire = Wire(mu, d, h)
            else:
                drag = Drag.free_space(mu, d, length)
                wire = Wire(mu, d, None)
        else:
            raise TailDescriptionError(
                f"{source}: give xi_perp_pa_s and xi_par_pa_s, or viscosity_pa_s with diameter_m "
                "(and optionally wall_distance_m)"
            )
    except TailDescriptionError:
        raise
    except ValueError as exc:
        raise TailDescriptionError(f"{source}: {exc}") from None
    return TailDescription(filament, drag, source, wire=wire)


def load_tail_description(path: str | Path) -> TailDescription:
    """Read a tail description YAML file.

    Raises:
        TailDescriptionError: If the file is missing, not YAML, or its values are wrong.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise TailDescriptionError(f"cannot read tail description {path}: {exc}") from None
    except UnicodeDecodeError:
        raise TailDescriptionError(
            f"tail description {path} is not a text (YAML) file: it holds binary data"
        ) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TailDescriptionError(f"tail description {path} is not valid YAML: {exc}") from None
    return tail_from_mapping(data, str(path))
