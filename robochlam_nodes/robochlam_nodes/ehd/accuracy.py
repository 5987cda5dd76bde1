"""The measured accuracy map: when the linear theory suffices, what the nonlinear solver needs.

Both answers come from tables measured by ``bench/accuracy_map.py`` (committed as
``ehd/data/accuracy_map.json``, loaded at import), not from rules of thumb:

* ``linear``: the relative error ``|<F>_linear - <F>_nonlinear| / |<F>_nonlinear|`` of the
  small-slope mean force (eq. 7) against the converged nonlinear one (eqs. 5-6, corrected
  eq. 6) on a grid of amplitudes a0 and dimensionless lengths calL. Both forces are exactly
  proportional to the force scale of eq. 8 at fixed (a0, calL, xi_par / xi_perp), so the
  table holds for any filament and fluid with the paper's ratio xi_par / xi_perp = 0.509
  (the tension term of eq. 6 depends weakly on that ratio).
* ``nonlinear``: the relative discretization error of the mean force for Chebyshev nodes n
  (at a fine time step) and for Radau IIA steps per period S (at a fine n), each against a
  converged reference, at a few (a0, calL); the error of (n, S) is bounded by the sum of the
  two, and the cost of every (n, S) pair is measured at the paper scene (a0 = 0.814,
  calL = 2.2).

Lookups are conservative: the largest value over the table points around the query. Outside the
table (:func:`outside` says why a scene is) a value is no measurement: ``auto`` does not trust it
and runs a check instead (``ehd.methods``). The lookups themselves still return edge values:
below the smallest a0 the linear error is scaled by (a0 / a0_min)^2 (it is second order in the
amplitude, so that is inside the measured region), above the largest a0 by
(a0 / a0_max)^p with p the local log-slope of the last two rows (at least 2); outside the calL
range the values of the two edge columns are used, and nonlinear errors outside the calL range
are multiplied by 10.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robochlam_nodes.ehd.errors import ConvergenceError, ModelError
from robochlam_nodes.ehd.scene import Scene, paper_scene

DATA_FILE = Path(__file__).resolve().parent / "data" / "accuracy_map.json"
"""Where the measured tables live (written by ``bench/accuracy_map.py``)."""

_OUTSIDE_CALL_FACTOR = 10.0

ProgressHook = Callable[[int, int], None]


def scene_at(amplitude_rad: float, dimensionless_length: float, base: Scene | None = None) -> Scene:
    """The ``base`` scene (default: the paper's tail) with omega set to give calL.

    Args:
        amplitude_rad: a0 [rad].
        dimensionless_length: calL; omega = calL^4 A / (xi_perp L^4).
        base: Filament and drag to use (default :func:`~robochlam_nodes.ehd.scene.paper_scene`).

    Returns:
        The scene.
    """
    base = paper_scene() if base is None else base
    return base.at_dimensionless_length(dimensionless_length, amplitude_rad)


def reference_resolution(dimensionless_length: float) -> tuple[int, int]:
    """(n_points, steps_per_period) of the converged nonlinear references of the linear map.

    Checked against the convergence table (relative error about 1e-5 or below over the map;
    small calL needs many steps: there the thrust is a small residue of a quasi-static motion).
    """
    if dimensionless_length < 1.2:
        return 25, 192
    if dimensionless_length < 2.0:
        return 25, 128
    if dimensionless_length < 4.0:
        return 33, 128
    return 41, 128


def _run(
    scene: Scene, n_points: int, steps: int, periodic_tolerance: float, max_periods: int = 120
) -> tuple[float, float]:
    """(mean force [N], wall time [s]) of one nonlinear periodic run."""
    from robochlam_nodes.ehd import nonlinear

    start = time.perf_counter()
    sol = nonlinear.solve_periodic(
        scene, n_points, steps, periodic_tolerance=periodic_tolerance, max_periods=max_periods
    )
    return sol.mean_force_n, time.perf_counter() - start


def _relative_error(scene: Scene, n_points: int, steps: int, ref: float, tol: float) -> float:
    """|F / ref - 1| of one run; 1 (unusable) when the run fails or does not become periodic."""
    try:
        force, _ = _run(scene, n_points, steps, tol, max_periods=40)
    except ConvergenceError:
        return 1.0
    return min(1.0, abs(force / ref - 1.0))


def measure_linear_errors(
    amplitudes_rad: Sequence[float],
    dimensionless_lengths: Sequence[float],
    on_step: ProgressHook | None = None,
    periodic_tolerance: float = 1e-6,
) -> dict[str, Any]:
    """Measure the linear theory's mean-force error against converged nonlinear runs.

    Args:
        amplitudes_rad: Grid of a0 [rad], increasing.
        dimensionless_lengths: Grid of calL, increasing.
        on_step: Progress hook ``on_step(done, total)``.
        periodic_tolerance: Periodicity test of the nonlinear references.

    Returns:
        A JSON-ready dict: the grids, ``relative_error`` |lin - nl| / |nl| and
        ``signed_error`` (lin - nl) / nl (rows: a0, columns: calL), the nonlinear mean forces
        [N] and the reference resolutions.
    """
    from robochlam_nodes.ehd import linear

    amps = [float(a) for a in amplitudes_rad]
    lens = [float(x) for x in dimensionless_lengths]
    signed = np.empty((len(amps), len(lens)))
    forces = np.empty_like(signed)
    total = signed.size
    done = 0
    for j, ell in enumerate(lens):
        n_ref, s_ref = reference_resolution(ell)
        for i, a0 in enumerate(amps):
            scene = scene_at(a0, ell)
            force, _ = _run(scene, n_ref, s_ref, periodic_tolerance)
            forces[i, j] = force
            signed[i, j] = (linear.mean_thrust(scene) - force) / force
            done += 1
            if on_step is not None:
                on_step(done, total)
    return {
        "amplitudes_rad": amps,
        "dimensionless_lengths": lens,
        "relative_error": np.abs(signed).tolist(),
        "signed_error": signed.tolist(),
        "nonlinear_mean_force_n": forces.tolist(),
        "reference_resolution": {str(x): list(reference_resolution(x)) for x in lens},
        "xi_par_over_xi_perp": paper_scene().drag.xi_par_pa_s / paper_scene().drag.xi_perp_pa_s,
    }


def time_reference_points(dimensionless_length: float) -> int:
    """Chebyshev nodes of the time-convergence runs (spatially converged to ~1e-6)."""
    return 25 if dimensionless_length < 3.0 else 33


def space_reference_points(dimensionless_length: float) -> int:
    """Chebyshev nodes of the space-convergence reference.

    Fewer at small calL: there the thrust is a small residue of large internal forces and the
    round-off of the Chebyshev 4th derivative (growing like n^8) would dominate.
    """
    if dimensionless_length < 1.2:
        return 25
    if dimensionless_length < 3.0:
        return 33
    return 41


def measure_convergence(
    amplitudes_rad: Sequence[float],
    dimensionless_lengths: Sequence[float],
    points: Sequence[int],
    steps: Sequence[int],
    space_reference_steps: int = 48,
    time_reference_steps: int = 128,
    on_step: ProgressHook | None = None,
    periodic_tolerance: float = 1e-6,
) -> dict[str, Any]:
    """Measure the nonlinear discretization error in space and in time at a few scenes.

    For every scene, with n_ref = :func:`space_reference_points`, S_s = ``space_reference_steps``,
    n_t = :func:`time_reference_points` and S_ref = ``time_reference_steps``:
    ``space_error[n] = |F(n, S_s) / F(n_ref, S_s) - 1|`` (the time error cancels) and
    ``time_error[S] = |F(n_t, S) / F(n_t, S_ref) - 1|`` (the space error cancels).
    A run that fails or is not periodic within 40 periods (too coarse) counts as error 1.

    Args:
        amplitudes_rad: a0 of the scenes [rad], increasing.
        dimensionless_lengths: calL of the scenes, increasing.
        points: Chebyshev node counts n to measure.
        steps: Steps per period S to measure.
        space_reference_steps: S_s of the space runs.
        time_reference_steps: S_ref of the time reference.
        on_step: Progress hook ``on_step(done, total)``.
        periodic_tolerance: Periodicity test of every run.

    Returns:
        A JSON-ready dict with the grids and ``space_error``/``time_error`` arrays of shape
        (len(a0), len(calL), len(points)) and (..., len(steps)).
    """
    amps = [float(a) for a in amplitudes_rad]
    lens = [float(x) for x in dimensionless_lengths]
    s_space = int(space_reference_steps)
    space = np.empty((len(amps), len(lens), len(points)))
    timing = np.empty((len(amps), len(lens), len(steps)))
    total = len(amps) * len(lens) * (2 + len(points) + len(steps))
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if on_step is not None:
            on_step(done, total)

    for i, a0 in enumerate(amps):
        for j, ell in enumerate(lens):
            scene = scene_at(a0, ell)
            ref, _ = _run(scene, space_reference_points(ell), s_space, periodic_tolerance)
            tick()
            for k, n in enumerate(points):
                space[i, j, k] = _relative_error(scene, int(n), s_space, ref, periodic_tolerance)
                tick()
            n_t = time_reference_points(ell)
            ref, _ = _run(scene, n_t, time_reference_steps, periodic_tolerance)
            tick()
            for k, s in enumerate(steps):
                timing[i, j, k] = _relative_error(scene, n_t, int(s), ref, periodic_tolerance)
                tick()
    return {
        "amplitudes_rad": amps,
        "dimensionless_lengths": lens,
        "points": [int(n) for n in points],
        "steps_per_period": [int(s) for s in steps],
        "space_reference_steps": s_space,
        "space_reference_points": {str(x): space_reference_points(x) for x in lens},
        "time_reference_steps": time_reference_steps,
        "time_reference_points": {str(x): time_reference_points(x) for x in lens},
        "space_error": space.tolist(),
        "time_error": timing.tolist(),
    }


def measure_cost(
    points: Sequence[int],
    steps: Sequence[int],
    scene: Scene | None = None,
    repeats: int = 3,
    on_step: ProgressHook | None = None,
) -> dict[str, Any]:
    """Cost [s] of a periodic nonlinear run for every (n, S) pair.

    Runs as :mod:`.methods` does (periodicity test 1e-5, start on the linear solution). The
    ranking uses the smallest CPU time of ``repeats`` runs (robust to other load on a shared
    machine); the median wall time is recorded beside it.

    Args:
        points: Chebyshev node counts.
        steps: Steps per period.
        scene: Where to measure (default: paper scene, a0 = 0.814, calL = 2.2).
        repeats: Runs per pair (the median is kept).
        on_step: Progress hook ``on_step(done, total)``.

    Returns:
        A JSON-ready dict with ``cost_s`` (CPU time of the fastest run) and
        ``median_wall_s``, each of shape (len(points), len(steps)).
    """
    scene = scene_at(0.814, 2.2) if scene is None else scene
    cost = np.empty((len(points), len(steps)))
    median = np.empty_like(cost)
    total = cost.size
    for k, n in enumerate(points):
        for m, s in enumerate(steps):
            times = []
            cpu = []
            for _ in range(repeats):
                c0 = time.process_time()
                times.append(_run(scene, int(n), int(s), 1e-5)[1])
                cpu.append(time.process_time() - c0)
            cost[k, m] = float(np.min(cpu))
            median[k, m] = float(np.median(times))
            if on_step is not None:
                on_step(k * len(steps) + m + 1, total)
    return {
        "points": [int(n) for n in points],
        "steps_per_period": [int(s) for s in steps],
        "amplitude_rad": scene.actuation.amplitude_rad,
        "dimensionless_length": scene.dimensionless_length,
        "cost_s": cost.tolist(),
        "median_wall_s": median.tolist(),
    }


PERIODIC_REFERENCE_PHASES = 32
"""Half-period samples of the periodic solver's references (harmonics up to 31)."""


def measure_periodic(
    amplitudes_rad: Sequence[float],
    dimensionless_lengths: Sequence[float],
    points: Sequence[int],
    harmonics: Sequence[int],
    cost_scene: Scene | None = None,
    repeats: int = 5,
    on_step: ProgressHook | None = None,
) -> dict[str, Any]:
    """Measure the periodic-orbit solver's discretization error and cost (:mod:`.periodic`).

    For every scene: ``space_error[n] = |F(n, K_ref) / F(n_ref, K_ref) - 1|`` with
    n_ref = :func:`space_reference_points` and K_ref = :data:`PERIODIC_REFERENCE_PHASES`, and
    ``time_error[K] = |F(n_t, K) / F(n_t, K_ref) - 1|`` with n_t = :func:`time_reference_points`.
    A solve that fails counts as error 1. ``cost_s[n][K]`` is the smallest CPU time of
    ``repeats`` solves from the linear guess (as ``METHODS['periodic']`` runs) at
    ``cost_scene`` (default a0 = 0.814, calL = 2.2); ``linear_cost_s`` the same for
    ``METHODS['linear']``.

    Args:
        amplitudes_rad: a0 of the scenes [rad], increasing.
        dimensionless_lengths: calL of the scenes, increasing.
        points: Chebyshev node counts n.
        harmonics: Half-period samples K (even).
        cost_scene: Where the cost is measured.
        repeats: Timed runs per pair.
        on_step: Progress hook ``on_step(done, total)``.

    Returns:
        A JSON-ready dict (the ``periodic`` section of the accuracy map).
    """
    from robochlam_nodes.ehd import linear, periodic

    amps = [float(a) for a in amplitudes_rad]
    lens = [float(x) for x in dimensionless_lengths]
    k_ref = PERIODIC_REFERENCE_PHASES
    space = np.empty((len(amps), len(lens), len(points)))
    timing = np.empty((len(amps), len(lens), len(harmonics)))
    total = len(amps) * len(lens) * (2 + len(points) + len(harmonics)) + len(points) * len(
        harmonics
    )
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if on_step is not None:
            on_step(done, total)

    def force(scene: Scene, n: int, k: int) -> float:
        return periodic.solve(scene, n, k).mean_force_n

    def rel(scene: Scene, n: int, k: int, ref: float) -> float:
        try:
            return min(1.0, abs(force(scene, n, k) / ref - 1.0))
        except ConvergenceError:
            return 1.0

    for i, a0 in enumerate(amps):
        for j, ell in enumerate(lens):
            scene = scene_at(a0, ell)
            ref = force(scene, space_reference_points(ell), k_ref)
            tick()
            for m, n in enumerate(points):
                space[i, j, m] = rel(scene, int(n), k_ref, ref)
                tick()
            n_t = time_reference_points(ell)
            ref = force(scene, n_t, k_ref)
            tick()
            for m, k in enumerate(harmonics):
                timing[i, j, m] = rel(scene, n_t, int(k), ref)
                tick()
    scene = scene_at(0.814, 2.2) if cost_scene is None else cost_scene
    cost = np.empty((len(points), len(harmonics)))
    for m, n in enumerate(points):
        for l_, k in enumerate(harmonics):
            cpu = []
            for _ in range(repeats):
                c0 = time.process_time()
                try:
                    periodic.solve(scene, int(n), int(k))
                except ConvergenceError:
                    pass
                cpu.append(time.process_time() - c0)
            cost[m, l_] = float(np.min(cpu))
            tick()
    cpu = []
    for _ in range(repeats):
        c0 = time.process_time()
        linear.solve(scene)
        cpu.append(time.process_time() - c0)
    return {
        "amplitudes_rad": amps,
        "dimensionless_lengths": lens,
        "points": [int(n) for n in points],
        "harmonics": [int(k) for k in harmonics],
        "reference_harmonics": k_ref,
        "space_reference_points": {str(x): space_reference_points(x) for x in lens},
        "time_reference_points": {str(x): time_reference_points(x) for x in lens},
        "space_error": space.tolist(),
        "time_error": timing.tolist(),
        "cost_amplitude_rad": scene.actuation.amplitude_rad,
        "cost_dimensionless_length": scene.dimensionless_length,
        "cost_s": cost.tolist(),
        "linear_cost_s": float(np.min(cpu)),
    }


def read_table(path: Path, what: str) -> dict[str, Any]:
    """The JSON object of a committed measured table (``what`` names it in the error).

    Raises:
        ModelError: If the file cannot be read or is not JSON.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(f"cannot read {what} {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ModelError(f"cannot read {what} {path}: not a JSON object")
    return data


def _bracket(grid: np.ndarray, value: float) -> tuple[int, int, bool]:
    """Indices of the grid points around ``value`` (the two edge ones outside), and outside?"""
    if value < grid[0]:
        return 0, min(1, grid.size - 1), True
    if value > grid[-1]:
        return max(grid.size - 2, 0), grid.size - 1, True
    j = int(np.searchsorted(grid, value, side="left"))
    if grid[j] == value:
        return j, j, False
    return j - 1, j, False


class AccuracyMap:
    """The measured tables and their conservative lookups (see the module docstring)."""

    def __init__(self, data: dict[str, Any]) -> None:
        try:
            lin = data["linear"]
            self._lin_a = np.asarray(lin["amplitudes_rad"], dtype=float)
            self._lin_l = np.asarray(lin["dimensionless_lengths"], dtype=float)
            self._lin_e = np.asarray(lin["relative_error"], dtype=float)
            conv = data["convergence"]
            self._conv_a = np.asarray(conv["amplitudes_rad"], dtype=float)
            self._conv_l = np.asarray(conv["dimensionless_lengths"], dtype=float)
            self._points = np.asarray(conv["points"], dtype=int)
            self._steps = np.asarray(conv["steps_per_period"], dtype=int)
            self._space = np.asarray(conv["space_error"], dtype=float)
            self._time = np.asarray(conv["time_error"], dtype=float)
            cost = data["cost"]
            cost_points = list(cost["points"])
            cost_steps = list(cost["steps_per_period"])
            cost_s = np.asarray(cost["cost_s"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"malformed accuracy map: {exc}") from None
        shape_ok = (
            self._lin_e.shape == (self._lin_a.size, self._lin_l.size)
            and self._space.shape == (self._conv_a.size, self._conv_l.size, self._points.size)
            and self._time.shape == (self._conv_a.size, self._conv_l.size, self._steps.size)
            and cost_s.shape == (len(cost_points), len(cost_steps))
        )
        if not shape_ok:
            raise ModelError("malformed accuracy map: table shapes do not match their grids")
        arrays = (self._lin_e, self._space, self._time, cost_s)
        if not all(np.all(np.isfinite(a)) and np.all(a >= 0.0) for a in arrays):
            raise ModelError("malformed accuracy map: tables must hold finite values >= 0")
        self._cost = np.empty((self._points.size, self._steps.size))
        for k, n in enumerate(self._points):
            for m, s in enumerate(self._steps):
                if n not in cost_points or s not in cost_steps:
                    raise ModelError(f"accuracy map has no cost for n = {n}, S = {s}")
                self._cost[k, m] = cost_s[cost_points.index(n), cost_steps.index(s)]

        self._periodic: dict[str, np.ndarray] | None = None
        self._linear_cost = math.inf
        if "periodic" in data:
            self._periodic = _periodic_tables(data["periodic"])
            self._linear_cost = float(data["periodic"].get("linear_cost_s", math.inf))

    @classmethod
    def load(cls, path: Path = DATA_FILE) -> AccuracyMap:
        """Read the committed JSON tables."""
        return cls(read_table(path, "the accuracy map"))

    def linear_relative_error(self, amplitude_rad: float, dimensionless_length: float) -> float:
        """Relative error of the linear mean force at (a0, calL) (conservative interpolation)."""
        a0 = _check("amplitude_rad", amplitude_rad, allow_zero=True)
        ell = _check("dimensionless_length", dimensionless_length)
        if a0 == 0.0:
            return 0.0
        j0, j1, _ = _bracket(self._lin_l, ell)
        cols = self._lin_e[:, j0 : j1 + 1].max(axis=1)
        amps = self._lin_a
        if a0 < amps[0]:
            return float(cols[0] * (a0 / amps[0]) ** 2)
        if a0 > amps[-1]:
            p = 2.0
            if amps.size > 1 and cols[-2] > 0.0 and cols[-1] > 0.0:
                p = max(2.0, math.log(cols[-1] / cols[-2]) / math.log(amps[-1] / amps[-2]))
            return float(cols[-1] * (a0 / amps[-1]) ** p)
        i0, i1, _ = _bracket(amps, a0)
        return float(cols[i0 : i1 + 1].max())

    def nonlinear_error(
        self,
        n_points: int,
        steps_per_period: int,
        amplitude_rad: float,
        dimensionless_length: float,
    ) -> float:
        """Estimated relative discretization error of the nonlinear mean force.

        For (n, S) not in the table, the next coarser table entries are used (finer
        resolutions are at least as accurate); below the table's coarsest entries the answer
        is 1 (no claim).
        """
        a0 = _check("amplitude_rad", amplitude_rad, allow_zero=True)
        ell = _check("dimensionless_length", dimensionless_length)
        ks = np.nonzero(self._points <= n_points)[0]
        ms = np.nonzero(self._steps <= steps_per_period)[0]
        if ks.size == 0 or ms.size == 0:
            return 1.0
        space, timing, factor = self._local(a0, ell)
        return float(min(1.0, factor * (space[ks[-1]] + timing[ms[-1]])))

    def _local(self, a0: float, ell: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Space and time error vectors (max over the surrounding scenes) and a safety factor."""
        i0, i1, _ = _bracket(self._conv_a, a0)
        if a0 < self._conv_a[0]:
            i0, i1 = 0, 0  # nearly linear: relative discretization error independent of a0
        j0, j1, outside = _bracket(self._conv_l, ell)
        space = self._space[i0 : i1 + 1, j0 : j1 + 1].max(axis=(0, 1))
        timing = self._time[i0 : i1 + 1, j0 : j1 + 1].max(axis=(0, 1))
        factor = _OUTSIDE_CALL_FACTOR if (outside or a0 > self._conv_a[-1]) else 1.0
        return space, timing, factor

    def nonlinear_resolution(
        self, tolerance: float, amplitude_rad: float, dimensionless_length: float
    ) -> tuple[int, int, float]:
        """Cheapest (n_points, steps_per_period) whose estimated error is within tolerance.

        Returns:
            (n_points, steps_per_period, estimated relative error). When no table resolution
            meets the tolerance, the most accurate one is returned with its (larger) error.
        """
        tol = _check("tolerance", tolerance)
        a0 = _check("amplitude_rad", amplitude_rad, allow_zero=True)
        ell = _check("dimensionless_length", dimensionless_length)
        space, timing, factor = self._local(a0, ell)
        err = factor * (space[:, None] + timing[None, :])
        ok = err <= tol
        if np.any(ok):
            cost = np.where(ok, self._cost, np.inf)
            k, m = np.unravel_index(int(np.argmin(cost)), cost.shape)
        else:
            k, m = np.unravel_index(int(np.argmin(err)), err.shape)
        return int(self._points[k]), int(self._steps[m]), float(min(1.0, err[k, m]))


    def outside(self, table: str, amplitude_rad: float, dimensionless_length: float) -> str:
        """Why (a0, calL) lies outside the measured region of a table; '' inside.

        Below the smallest a0 is inside: the errors there are those of the smallest a0 or
        smaller (second order in the amplitude), not an extrapolation.

        Args:
            table: "linear", "nonlinear" or "periodic".
            amplitude_rad: a0 [rad].
            dimensionless_length: calL.
        """
        a0 = _check("amplitude_rad", amplitude_rad, allow_zero=True)
        ell = _check("dimensionless_length", dimensionless_length)
        if table == "linear":
            amps, lens = self._lin_a, self._lin_l
        elif table == "nonlinear":
            amps, lens = self._conv_a, self._conv_l
        elif table == "periodic":
            if self._periodic is None:
                return "the accuracy map has no periodic-solver tables"
            amps, lens = self._periodic["a"], self._periodic["l"]
        else:
            raise ValueError(f"table must be linear, nonlinear or periodic, got {table!r}")
        reasons = []
        if not lens[0] <= ell <= lens[-1]:
            reasons.append(
                f"calL {ell:.3g} outside the measured {lens[0]:g}-{lens[-1]:g} of the {table} table"
            )
        if a0 > amps[-1]:
            reasons.append(f"a0 {a0:.3g} rad above the measured {amps[-1]:g} of the {table} table")
        return "; ".join(reasons)

    def linear_cost(self) -> float:
        """Measured cost [s] of METHODS['linear'] (inf when not measured)."""
        return self._linear_cost

    def nonlinear_cost(self, n_points: int, steps_per_period: int) -> float:
        """Measured cost [s] of a nonlinear run at a table resolution (inf elsewhere)."""
        k = np.nonzero(self._points == n_points)[0]
        m = np.nonzero(self._steps == steps_per_period)[0]
        if k.size == 0 or m.size == 0:
            return math.inf
        return float(self._cost[k[0], m[0]])

    def _periodic_local(self, a0: float, ell: float) -> tuple[np.ndarray, np.ndarray, float]:
        tab = self._periodic
        if tab is None:
            raise ModelError("the accuracy map has no periodic-solver tables")
        i0, i1, _ = _bracket(tab["a"], a0)
        if a0 < tab["a"][0]:
            i0, i1 = 0, 0
        j0, j1, outside = _bracket(tab["l"], ell)
        space = tab["space"][i0 : i1 + 1, j0 : j1 + 1].max(axis=(0, 1))
        timing = tab["time"][i0 : i1 + 1, j0 : j1 + 1].max(axis=(0, 1))
        factor = _OUTSIDE_CALL_FACTOR if (outside or a0 > tab["a"][-1]) else 1.0
        return space, timing, factor

    def periodic_error(
        self, n_points: int, n_harmonics: int, amplitude_rad: float, dimensionless_length: float
    ) -> float:
        """Estimated relative discretization error of the periodic solver at (n, K).

        Off-table resolutions use the next coarser entries; below the table the answer is 1.
        """
        a0 = _check("amplitude_rad", amplitude_rad, allow_zero=True)
        ell = _check("dimensionless_length", dimensionless_length)
        tab = self._periodic
        if tab is None:
            raise ModelError("the accuracy map has no periodic-solver tables")
        ks = np.nonzero(tab["points"] <= n_points)[0]
        ms = np.nonzero(tab["harmonics"] <= n_harmonics)[0]
        if ks.size == 0 or ms.size == 0:
            return 1.0
        space, timing, factor = self._periodic_local(a0, ell)
        return float(min(1.0, factor * (space[ks[-1]] + timing[ms[-1]])))

    def periodic_resolution(
        self, tolerance: float, amplitude_rad: float, dimensionless_length: float
    ) -> tuple[int, int, float, float]:
        """Cheapest (n_points, n_harmonics) of the periodic solver within tolerance.

        Returns:
            (n_points, K, estimated relative error, measured cost [s]); when no resolution
            meets the tolerance, the most accurate one with its (larger) error.
        """
        tol = _check("tolerance", tolerance)
        a0 = _check("amplitude_rad", amplitude_rad, allow_zero=True)
        ell = _check("dimensionless_length", dimensionless_length)
        space, timing, factor = self._periodic_local(a0, ell)
        tab = self._periodic
        assert tab is not None
        err = factor * (space[:, None] + timing[None, :])
        ok = err <= tol
        if np.any(ok):
            k, m = np.unravel_index(int(np.argmin(np.where(ok, tab["cost"], np.inf))), err.shape)
        else:
            k, m = np.unravel_index(int(np.argmin(err)), err.shape)
        return (
            int(tab["points"][k]),
            int(tab["harmonics"][m]),
            float(min(1.0, err[k, m])),
            float(tab["cost"][k, m]),
        )


def _periodic_tables(section: dict[str, Any]) -> dict[str, np.ndarray]:
    """The periodic section of the map as arrays, validated."""
    try:
        tab = {
            "a": np.asarray(section["amplitudes_rad"], dtype=float),
            "l": np.asarray(section["dimensionless_lengths"], dtype=float),
            "points": np.asarray(section["points"], dtype=int),
            "harmonics": np.asarray(section["harmonics"], dtype=int),
            "space": np.asarray(section["space_error"], dtype=float),
            "time": np.asarray(section["time_error"], dtype=float),
            "cost": np.asarray(section["cost_s"], dtype=float),
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"malformed accuracy map (periodic): {exc}") from None
    na, nl = tab["a"].size, tab["l"].size
    if (
        tab["space"].shape != (na, nl, tab["points"].size)
        or tab["time"].shape != (na, nl, tab["harmonics"].size)
        or tab["cost"].shape != (tab["points"].size, tab["harmonics"].size)
    ):
        raise ModelError("malformed accuracy map (periodic): table shapes do not match")
    for key in ("space", "time", "cost"):
        if not (np.all(np.isfinite(tab[key])) and np.all(tab[key] >= 0.0)):
            raise ModelError("malformed accuracy map (periodic): values must be finite, >= 0")
    return tab


def _check(name: str, value: float, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value}")
    return value


_MAP: AccuracyMap | None = None
_MAP_ERROR: ModelError | None = None
try:
    _MAP = AccuracyMap.load()
except ModelError as _exc:
    _MAP_ERROR = _exc


def _table() -> AccuracyMap:
    if _MAP is None:
        raise ModelError(f"no measured accuracy map: {_MAP_ERROR}")
    return _MAP


def linear_relative_error(amplitude_rad: float, dimensionless_length: float) -> float:
    """Relative error of the linear mean force vs the converged nonlinear one.

    Interpolated conservatively (max over the surrounding measured grid points) from the
    committed table; extrapolated outside it as described in the module docstring.

    Args:
        amplitude_rad: a0 [rad], >= 0.
        dimensionless_length: calL, > 0.

    Returns:
        The relative error |<F>_lin - <F>_nl| / |<F>_nl| (>= 0).

    Raises:
        ValueError: For non-finite or out-of-range arguments.
        ModelError: If the measured table is missing or malformed.
    """
    return _table().linear_relative_error(amplitude_rad, dimensionless_length)


def nonlinear_resolution(
    tolerance: float, amplitude_rad: float, dimensionless_length: float
) -> tuple[int, int, float]:
    """Cheapest measured nonlinear resolution meeting a relative tolerance of the mean force.

    Args:
        tolerance: Requested relative error, > 0.
        amplitude_rad: a0 [rad].
        dimensionless_length: calL.

    Returns:
        (n_points, steps_per_period, estimated relative discretization error); the estimate
        exceeds ``tolerance`` only when no measured resolution reaches it.

    Raises:
        ValueError: For non-finite or out-of-range arguments.
        ModelError: If the measured table is missing or malformed.
    """
    return _table().nonlinear_resolution(tolerance, amplitude_rad, dimensionless_length)


def nonlinear_error(
    n_points: int, steps_per_period: int, amplitude_rad: float, dimensionless_length: float
) -> float:
    """Estimated relative discretization error of a resolution (AccuracyMap.nonlinear_error)."""
    table = _table()
    return table.nonlinear_error(n_points, steps_per_period, amplitude_rad, dimensionless_length)


def periodic_resolution(
    tolerance: float, amplitude_rad: float, dimensionless_length: float
) -> tuple[int, int, float, float]:
    """Cheapest measured periodic-solver resolution within a relative tolerance.

    Returns:
        (n_points, K half-period samples, estimated relative error, measured cost [s]).

    Raises:
        ValueError: For non-finite or out-of-range arguments.
        ModelError: If the measured table is missing or malformed.
    """
    return _table().periodic_resolution(tolerance, amplitude_rad, dimensionless_length)


def periodic_error(
    n_points: int, n_harmonics: int, amplitude_rad: float, dimensionless_length: float
) -> float:
    """Estimated relative error of the periodic solver at (n, K) (AccuracyMap.periodic_error)."""
    return _table().periodic_error(n_points, n_harmonics, amplitude_rad, dimensionless_length)


def outside(table: str, amplitude_rad: float, dimensionless_length: float) -> str:
    """Why (a0, calL) is outside the measured region of a table ('' inside): AccuracyMap.outside.

    Raises:
        ModelError: If the measured table is missing or malformed.
    """
    return _table().outside(table, amplitude_rad, dimensionless_length)


def linear_cost() -> float:
    """Measured cost [s] of METHODS['linear'] (inf when the map has none)."""
    return _table().linear_cost()


def nonlinear_cost(n_points: int, steps_per_period: int) -> float:
    """Measured cost [s] of a nonlinear run at a table resolution (inf elsewhere)."""
    return _table().nonlinear_cost(n_points, steps_per_period)
