"""The paper's own campaign (Fig. 2) made on the virtual rig: one virtual sweep per data set.

The paper's data sets: stainless-steel tails of 18 to 30 cm, D = 0.50 mm (A = 6.1e-4 N m^2) at
a0 = 0.435 rad and D = 0.61 mm (A = 1.3e-3 N m^2) at a0 = 0.814 rad. The drag of the 0.50 mm
wire is the paper's (xi_perp = 6.82, xi_par = 3.47 Pa s); that of the 0.61 mm wire is scaled
by the near-wall ratio ``ln(2 h / a_0.50) / ln(2 h / a_0.61)`` (De Mestre & Russel, the form of
:meth:`~robochlam_nodes.ehd.scene.Drag.near_wall`) with the paper's side-wall distance h = 4.5
cm (+3.5 %).

Each data set is an ordinary ``robochlam sweep`` folder (:func:`robochlam_nodes.sweep.run_sweep`
on the in-process virtual rig, its true tail ``stiffness_factor`` times stiffer than the
nominal one) under ``DIR/<name>/sweep``, its nominal tail in ``DIR/<name>/tail.yaml``, and
``DIR/campaign.yaml`` lists them with the true tail under ``truth`` and, as the relative
uncertainties of the nominal A and drag (``stiffness_rel_uncertainty``,
``drag_rel_uncertainty``), what the virtual lab knows: ``|factor - 1|``. The calL grids of the data
sets are staggered (data set k of n is shifted by (k + 1/2) / n - 1/2 of its grid step, the
ends clipped to the range) so that the pooled collapse samples calL densely. A finished data
set in the folder is kept and an unfinished sweep resumed (an interrupted make continues).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from robochlam_nodes.analysis.tail import TailDescription
from robochlam_nodes.campaign.errors import CampaignError
from robochlam_nodes.campaign.spec import CAMPAIGN_FILE
from robochlam_nodes.ehd.scene import (
    PAPER_XI_PAR_PA_S,
    PAPER_XI_PERP_PA_S,
    Drag,
    Filament,
    omega_for_dimensionless_length,
)

#: The paper's side-wall distance [m] (sets the diameter dependence of the drag).
WALL_DISTANCE_M = 0.045
#: (label, diameter [m], stiffness A [N m^2], amplitude a0 [rad]) of the paper's wires.
PAPER_WIRES = (("D0.50", 0.50e-3, 6.1e-4, 0.435), ("D0.61", 0.61e-3, 1.3e-3, 0.814))
PAPER_LENGTHS_M = (0.18, 0.24, 0.30)
#: The paper's motor: 0.4 to 5 rad/s.
PAPER_OMEGA_RANGE = (0.4, 5.0)
@dataclass(frozen=True, slots=True)
class VirtualDataSet:
    """One data set of a virtual campaign: a nominal tail, an amplitude and its calL grid."""

    name: str
    tail: TailDescription
    amplitude_rad: float
    ells: tuple[float, ...]


def wire_drag(diameter_m: float) -> Drag:
    """The paper's drag scaled from its 0.50 mm wire to ``diameter_m`` (module docstring)."""
    ratio = (math.log(2 * WALL_DISTANCE_M / 0.25e-3)
             / math.log(2 * WALL_DISTANCE_M / (0.5 * diameter_m)))
    return Drag(PAPER_XI_PERP_PA_S * ratio, PAPER_XI_PAR_PA_S * ratio)


def paper_datasets(lengths_m: Sequence[float] = PAPER_LENGTHS_M, frequencies: int = 6,
                   ell_range: tuple[float, float] = (1.0, 4.0),
                   omega_range: tuple[float, float] = PAPER_OMEGA_RANGE,
                   wires: Sequence[tuple[str, float, float, float]] = PAPER_WIRES,
                   ) -> list[VirtualDataSet]:
    """The paper's data sets: every length with every wire, each over its reachable calL.

    A data set sweeps ``frequencies`` calL values over ``ell_range`` intersected with what the
    motor's ``omega_range`` reaches on that tail (the paper's 0.4-5 rad/s: a 30 cm, 0.50 mm tail
    cannot go below calL = 2.45), on a grid staggered by data set (module docstring).

    Args:
        lengths_m: Tail lengths [m].
        frequencies: Frequencies per data set, >= 1.
        ell_range: calL span (lo, hi) asked of every data set.
        omega_range: Angular frequencies the motor reaches [rad/s].
        wires: (label, diameter [m], A [N m^2], a0 [rad]) per wire.

    Raises:
        ValueError: For an empty range, or a tail that cannot reach any calL of ``ell_range``.
    """
    if frequencies < 1:
        raise ValueError(f"frequencies must be >= 1, got {frequencies}")
    if not 0.0 < ell_range[0] <= ell_range[1]:
        raise ValueError(f"calL range must satisfy 0 < lo <= hi, got {ell_range}")
    if not 0.0 < omega_range[0] <= omega_range[1]:
        raise ValueError(f"omega range must satisfy 0 < lo <= hi rad/s, got {omega_range}")
    combos = [(length, wire) for wire in wires for length in lengths_m]
    out = []
    for k, (length, (label, diameter, stiffness, amplitude)) in enumerate(combos):
        tail = TailDescription(Filament(float(length), stiffness), wire_drag(diameter),
                               f"virtual campaign: L = {length:g} m, {label}")
        reach = [tail.scene(amplitude, w).dimensionless_length for w in omega_range]
        lo, hi = max(ell_range[0], reach[0]), min(ell_range[1], reach[1])
        if lo > hi:
            raise ValueError(f"the {length:g} m {label} tail reaches calL {reach[0]:.3g} to "
                             f"{reach[1]:.3g} only, outside {ell_range}")
        offset = (k + 0.5) / len(combos) if frequencies > 1 else 0.5
        step = (hi - lo) / max(frequencies - 1, 1)
        ells = lo + step * (np.arange(frequencies) + offset - 0.5) if frequencies > 1 else (
            np.array([0.5 * (lo + hi)]))
        ells = np.clip(ells, lo, hi)
        out.append(VirtualDataSet(f"L{round(length * 100):02d}_{label}_a{amplitude:g}", tail,
                                  amplitude, tuple(float(e) for e in ells)))
    return out


def _tail_mapping(tail: TailDescription) -> dict[str, float]:
    return {"length_m": tail.filament.length_m, "stiffness_n_m2": tail.filament.stiffness_n_m2,
            "xi_perp_pa_s": tail.drag.xi_perp_pa_s, "xi_par_pa_s": tail.drag.xi_par_pa_s}


def make_virtual_campaign(
    folder: str | Path,
    datasets: Sequence[VirtualDataSet],
    settings: Any = None,
    backend_config: Any = None,
    on_dataset: Callable[[int, int, str], None] | None = None,
    progress: Callable[[Any], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> Path:
    """Sweep every data set on the virtual rig into ``folder``; returns the campaign file.

    Args:
        folder: The campaign folder (created; a finished data set in it is kept).
        datasets: The data sets (:func:`paper_datasets`).
        settings: :class:`~robochlam_nodes.sweep.plan.SweepSettings` (its amplitude is replaced
            by each data set's, its rest and settling raised to ``sweep.plan.REST_RELAXATIONS``
            times the tail's relaxation time, :func:`_settled`); default the sweep's
            defaults.
        backend_config: :class:`~robochlam_nodes.sweep.virtual.VirtualBackendConfig`.
        on_dataset: Called as ``on_dataset(k, n, name)`` before each data set.
        progress: The sweep's per-point progress hook.
        stop: Stop request (SweepInterrupted is raised; the finished points are kept).

    Raises:
        CampaignError: If ``folder`` holds something other than a virtual campaign.
        SweepInterrupted: When stopped.
    """
    from robochlam_nodes.sweep.plan import SweepPlan, SweepSettings
    from robochlam_nodes.sweep.runner import run_sweep
    from robochlam_nodes.sweep.state import STATE_FILE, load_state
    from robochlam_nodes.sweep.virtual import VirtualBackendConfig

    root = Path(folder)
    ours = {ds.name for ds in datasets} | {CAMPAIGN_FILE}
    if root.exists() and (not root.is_dir() or any(
            p.name not in ours and not p.name.startswith(".") for p in root.iterdir())):
        raise CampaignError(f"{root} holds files other than a virtual campaign of these data "
                            "sets: choose a new folder")
    root.mkdir(parents=True, exist_ok=True)
    base = settings if settings is not None else SweepSettings()
    config = backend_config if backend_config is not None else VirtualBackendConfig()
    entries = []
    for k, ds in enumerate(datasets):
        if on_dataset is not None:
            on_dataset(k, len(datasets), ds.name)
        omegas = [omega_for_dimensionless_length(e, ds.tail.filament, ds.tail.drag)
                  for e in ds.ells]
        plan = SweepPlan.from_omegas(ds.tail, _settled(base, ds, max(omegas)), omegas)
        sweep = root / ds.name / "sweep"
        sweep.parent.mkdir(parents=True, exist_ok=True)
        (sweep.parent / "tail.yaml").write_text(yaml.safe_dump(_tail_mapping(ds.tail)))
        resume = (sweep / STATE_FILE).exists()
        if not (resume and len(load_state(sweep).done()) == len(plan.points)):
            run_sweep(plan, sweep, resume=resume, backend_config=config, progress=progress,
                      stop=stop, figures=False)
        entries.append({
            "name": ds.name, "tail": f"{ds.name}/tail.yaml", "amplitude_rad": ds.amplitude_rad,
            "sweeps": [f"{ds.name}/sweep"],
            # What the virtual lab knows of its nominal tail: off by the rig's factors.
            "stiffness_rel_uncertainty": abs(config.stiffness_factor - 1.0),
            "drag_rel_uncertainty": abs(config.drag_factor - 1.0),
            "truth": {"stiffness_n_m2": ds.tail.filament.stiffness_n_m2 * config.stiffness_factor,
                      "xi_perp_pa_s": ds.tail.drag.xi_perp_pa_s * config.drag_factor,
                      "xi_par_pa_s": ds.tail.drag.xi_par_pa_s * config.drag_factor},
        })
        _write_campaign(root, entries)
    return root / CAMPAIGN_FILE


def _settled(base: Any, ds: VirtualDataSet, omega_max: float) -> Any:
    """The data set's sweep settings: its amplitude, rest and settling long enough for its tail.

    (``sweep.plan.settled_for``: with 0.5 s of rest, the 24 cm, 0.61 mm tail, 1.4 s, read
    0.6-0.8 % low at calL 1.7-2.0; 2 settling periods left the 30 cm, 0.61 mm tail, 2.7 periods
    at calL 3.8, 0.15 % high.) The settling is counted at the data set's highest frequency.
    """
    import dataclasses

    from robochlam_nodes.sweep.plan import settled_for

    return settled_for(dataclasses.replace(base, amplitude_rad=ds.amplitude_rad), ds.tail,
                       omega_max)


def _write_campaign(root: Path, entries: list[dict[str, Any]]) -> None:
    """Write campaign.yaml atomically (the data sets finished so far)."""
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".campaign.", suffix=".yaml", dir=root)
    with os.fdopen(fd, "w") as fh:
        yaml.safe_dump({"name": root.name, "datasets": entries}, fh, sort_keys=False)
    os.replace(tmp, root / CAMPAIGN_FILE)
