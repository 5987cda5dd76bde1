"""A campaign: data sets of one tail and one amplitude each, from a YAML file or a folder of sweeps.

Campaign file (docs/formats.md, "Campaign file"), paths relative to the file::

    name: paper-fig2                 # optional
    datasets:
      - name: L18_D0.50_a0.435       # unique, [A-Za-z0-9_.-]
        tail: L18_D0.50_a0.435/tail.yaml   # a tail description file, or the mapping inline
        amplitude_rad: 0.435         # optional: the nominal a0, conditions are checked against it
        sweeps: [L18_D0.50_a0.435/sweep]   # sweep folders (their bags/segment_*), and/or
        bags: [other_lab/run1.mcap]  # bags (directories or storage files)
        calibration: calib.yaml      # optional: tail calibration to track camera frames
        stiffness_rel_uncertainty: 0.03    # optional: 1-sigma of the nominal A / A (default 0)
        drag_rel_uncertainty: 0.02   # optional: 1-sigma of a common factor of the nominal xi
        truth:                       # optional: the true tail of a virtual data set
          stiffness_n_m2: 6.283e-4
          xi_perp_pa_s: 6.82

A folder instead of a file: its ``campaign.yaml`` when it has one; else every sweep folder in it
(a folder holding ``sweep_state.json``, the folder itself or its direct sub-folders) is one data
set, with the tail and amplitude of the sweep's own plan.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robochlam_nodes.analysis.errors import TailDescriptionError
from robochlam_nodes.analysis.tail import TailDescription, load_tail_description, tail_from_mapping
from robochlam_nodes.campaign.errors import CampaignFileError

CAMPAIGN_FILE = "campaign.yaml"
SWEEP_STATE = "sweep_state.json"
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
_DATASET_KEYS = {"name", "tail", "amplitude_rad", "sweeps", "bags", "calibration", "truth",
                 "stiffness_rel_uncertainty", "drag_rel_uncertainty"}
_TRUTH_KEYS = {"stiffness_n_m2", "xi_perp_pa_s", "xi_par_pa_s"}


@dataclass(frozen=True, slots=True)
class DataSet:
    """One tail at one amplitude, swept in omega.

    Attributes:
        name: Unique name (table rows, markers, cache).
        tail: Nominal tail and fluid (nondimensionalizes this data set: A, xi_perp - xi_par).
        bags: The bags (absolute paths), in the order given.
        amplitude_rad: Nominal a0 [rad], or None (then taken from each condition).
        calibration: Tail calibration file for camera frames, or None.
        truth: True stiffness and drag of a virtual data set (SI), empty otherwise.
        stiffness_rel_uncertainty: Relative 1-sigma of the nominal A (a systematic of the
            nondimensionalization shared by all the data set's conditions; 0: exact).
        drag_rel_uncertainty: Relative 1-sigma of the nominal drag, as a common factor of
            xi_perp and xi_par (the oil's viscosity; the drag ratio is kept; 0: exact).
    """

    name: str
    tail: TailDescription
    bags: tuple[Path, ...]
    amplitude_rad: float | None = None
    calibration: Path | None = None
    truth: dict[str, float] = field(default_factory=dict)
    stiffness_rel_uncertainty: float = 0.0
    drag_rel_uncertainty: float = 0.0


@dataclass(frozen=True, slots=True)
class Campaign:
    """The data sets of a campaign and where they were read from."""

    source: Path
    name: str
    datasets: tuple[DataSet, ...]

    def bag_count(self) -> int:
        """Bags over all data sets."""
        return sum(len(d.bags) for d in self.datasets)


def sweep_bags(folder: Path) -> tuple[Path, ...]:
    """The segment bags of a sweep folder (those its state lists and that exist).

    Raises:
        CampaignFileError: Without a readable ``sweep_state.json``.
    """
    state = _read_state(folder)
    bags = tuple(folder / str(s) for s in state.get("segments", []) if (folder / str(s)).exists())
    if not bags:
        raise CampaignFileError(f"sweep folder {folder} holds no segment bag yet")
    return bags


def _read_state(folder: Path) -> dict[str, Any]:
    path = folder / SWEEP_STATE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise CampaignFileError(f"{folder} is not a sweep folder (no {SWEEP_STATE})") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise CampaignFileError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("plan"), dict):
        raise CampaignFileError(f"{path} is not a sweep state (no plan)")
    return data


def _sweep_dataset(folder: Path) -> DataSet:
    """A data set from one sweep folder: the tail and amplitude of its plan."""
    plan = _read_state(folder)["plan"]
    try:
        t = plan["tail"]
        tail = tail_from_mapping({k: t[k] for k in ("length_m", "stiffness_n_m2", "xi_perp_pa_s",
                                                     "xi_par_pa_s")}, f"{folder}/{SWEEP_STATE}")
        amplitude = float(plan["settings"]["amplitude_rad"])
    except (KeyError, TypeError) as exc:
        raise CampaignFileError(f"{folder}/{SWEEP_STATE}: plan without tail or amplitude ({exc})"
                                ) from None
    return DataSet(folder.name, tail, sweep_bags(folder), amplitude)


def _paths(item: dict[str, Any], key: str, base: Path, where: str) -> list[Path]:
    value = item.get(key, [])
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise CampaignFileError(f"{where}: {key} must be a path or a list of paths")
    return [(base / v).resolve() for v in value]


def _tail(item: dict[str, Any], base: Path, where: str) -> TailDescription:
    value = item.get("tail")
    try:
        if isinstance(value, str):
            return load_tail_description(base / value)
        if isinstance(value, dict):
            return tail_from_mapping(value, f"{where}: tail")
    except TailDescriptionError as exc:
        raise CampaignFileError(f"{where}: {exc}") from None
    raise CampaignFileError(f"{where}: tail must be a tail description file or mapping")


def _truth(item: dict[str, Any], where: str) -> dict[str, float]:
    value = item.get("truth") or {}
    if not isinstance(value, dict) or set(value) - _TRUTH_KEYS:
        raise CampaignFileError(f"{where}: truth takes {', '.join(sorted(_TRUTH_KEYS))}")
    out = {}
    for key, v in value.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not (
                math.isfinite(v) and v > 0):
            raise CampaignFileError(f"{where}: truth {key} must be a number > 0, got {v!r}")
        out[key] = float(v)
    return out


def _relative(item: dict[str, Any], key: str, where: str) -> float:
    value = item.get(key, 0.0)
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and 0.0 <= value < 1.0):
        raise CampaignFileError(f"{where}: {key} must be a relative 1-sigma in [0, 1), got "
                                f"{value!r}")
    return float(value)


def _dataset(item: Any, k: int, base: Path, source: Path) -> DataSet:
    where = f"{source}: datasets[{k}]"
    if not isinstance(item, dict):
        raise CampaignFileError(f"{where} must be a mapping")
    if unknown := sorted(set(item) - _DATASET_KEYS):
        raise CampaignFileError(f"{where}: unknown keys {', '.join(unknown)}; allowed: "
                                f"{', '.join(sorted(_DATASET_KEYS))}")
    name = item.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise CampaignFileError(f"{where}: name must be letters, digits, '_', '.', '-'; got "
                                f"{name!r}")
    amp = item.get("amplitude_rad")
    if amp is not None and (isinstance(amp, bool) or not isinstance(amp, int | float)
                            or not 0.0 < amp < math.pi / 2):
        raise CampaignFileError(f"{where}: amplitude_rad must be in (0, pi/2), got {amp!r}")
    bags: list[Path] = []
    for folder in _paths(item, "sweeps", base, where):
        bags.extend(sweep_bags(folder))
    for bag in _paths(item, "bags", base, where):
        if not bag.exists():
            raise CampaignFileError(f"{where}: bag {bag} does not exist")
        bags.append(bag)
    if not bags:
        raise CampaignFileError(f"{where}: no bags (give sweeps and/or bags)")
    calibration = item.get("calibration")
    if calibration is not None and not isinstance(calibration, str):
        raise CampaignFileError(f"{where}: calibration must be a path")
    return DataSet(name, _tail(item, base, where), tuple(bags),
                   None if amp is None else float(amp),
                   None if calibration is None else (base / calibration).resolve(),
                   _truth(item, where), _relative(item, "stiffness_rel_uncertainty", where),
                   _relative(item, "drag_rel_uncertainty", where))


def load_campaign_file(path: str | Path) -> Campaign:
    """Read a campaign file (module docstring).

    Raises:
        CampaignFileError: Naming the file, the data set and the key at fault.
    """
    path = Path(path).resolve()
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignFileError(f"cannot read campaign file {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise CampaignFileError(f"campaign file {path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("datasets"), list):
        raise CampaignFileError(f"campaign file {path}: expected a mapping with a list 'datasets'")
    if unknown := sorted(set(data) - {"name", "datasets"}):
        raise CampaignFileError(f"campaign file {path}: unknown keys {', '.join(unknown)}")
    datasets = tuple(_dataset(item, k, path.parent, path) for k, item in
                     enumerate(data["datasets"]))
    if not datasets:
        raise CampaignFileError(f"campaign file {path} has no data sets")
    names = [d.name for d in datasets]
    if dupes := sorted({n for n in names if names.count(n) > 1}):
        raise CampaignFileError(f"campaign file {path}: data set names repeat: {', '.join(dupes)}")
    return Campaign(path, str(data.get("name") or path.parent.name), datasets)


def load_campaign(source: str | Path) -> Campaign:
    """A campaign file, a folder with ``campaign.yaml``, or a folder of sweep folders.

    Raises:
        CampaignFileError: When nothing there makes a campaign.
    """
    path = Path(source)
    if not path.exists():
        raise CampaignFileError(f"campaign {path} does not exist")
    if path.is_file():
        return load_campaign_file(path)
    if (path / CAMPAIGN_FILE).is_file():
        return load_campaign_file(path / CAMPAIGN_FILE)
    path = path.resolve()
    if (path / SWEEP_STATE).is_file():
        folders = [path]
    else:
        folders = sorted(p for p in path.iterdir() if (p / SWEEP_STATE).is_file())
    if not folders:
        raise CampaignFileError(f"{path} holds neither {CAMPAIGN_FILE} nor sweep folders "
                                f"(folders with {SWEEP_STATE})")
    return Campaign(path, path.name, tuple(_sweep_dataset(f) for f in folders))
