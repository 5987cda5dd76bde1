"""PyElastica peer: the same angle-actuated tail as a Cosserat rod, against our nonlinear solver.

PyElastica (PyPI ``pyelastica``, a bench-only dependency) integrates an inertial, extensible,
shearable Cosserat rod explicitly (position Verlet). To model our overdamped, inextensible
elastica at an affordable step we:

* drive the director of element 0 to the base angle ``a0 sin(omega t)`` about z (a custom
  constraint, ``DrivenAngleBC``), either with node 0 fixed at the origin (``base="clamped"``,
  PyElastica's usual clamp: the rigid first element costs first order in ds) or with element 0
  pivoting about its midpoint at the origin (``base="centred"``, the default of the bench);
* apply resistive-force-theory drag ``f = -[xi_perp n n + xi_par t t] . v`` per node with the
  same xi_perp, xi_par (a custom forcing, :class:`ResistiveForceTheory`), using the node
  tangent (mean of the adjacent element tangents) and the Voronoi length;
* scale the inertia: mass per length ``mu = eps xi_perp / omega`` with the Reynolds-like ratio
  ``eps = mu omega / xi_perp`` (inertial over viscous force) set to 0.003 (the real wire has
  3e-4; the bench measures the bias, about +2 % per 0.01 of eps); the rotational inertia of
  the cross-sections is raised to keep the shear-rotation mode stable at the chosen step (its
  torque is then still below 1e-5 of the viscous one);
* soften stretching and shear to ``S = 4 A / ds^2`` (strains stay below 1e-4 under the
  tensions of this scene), which puts their stability limit at the bending one,
  ``dt < ds^2 sqrt(mu / A) / 2``.

The thrust is the x-force the tail exerts on the body, ``-sum f_x`` of the drag on the tail's
nodes (inertia negligible), averaged over the third period from rest (the transient decays by
about 0.03 per period at calL = 2.2).

    python bench/pyelastica_peer.py [--elements 10 20 40]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.ehd import nonlinear  # noqa: E402
from robochlam_nodes.ehd.scene import Scene, paper_scene  # noqa: E402

RESULTS = ROOT / "bench" / "results"
REYNOLDS_RATIO = 0.003
PERIODS = 3
WIRE_RADIUS_M = 0.25e-3


def stable_dt(
    scene: Scene, n_elements: int, safety: float = 0.5, reynolds_ratio: float = REYNOLDS_RATIO
) -> float:
    """A step inside the explicit bending limit ``ds^2 sqrt(mu / A) / 2`` [s]."""
    ds = scene.filament.length_m / n_elements
    mu = reynolds_ratio * scene.drag.xi_perp_pa_s / scene.actuation.angular_frequency_rad_s
    return safety * 0.5 * ds * ds * math.sqrt(mu / scene.filament.stiffness_n_m2)


def run_pyelastica(
    scene: Scene,
    n_elements: int,
    dt_s: float,
    *,
    reynolds_ratio: float = REYNOLDS_RATIO,
    base: str = "clamped",
) -> tuple[float, float]:
    """Period-mean thrust [N] and wall time [s] of a PyElastica run of the scene.

    Args:
        scene: Filament, drag and actuation (phase offset ignored: starts at phase 0).
        n_elements: Rod elements.
        dt_s: Explicit time step [s] (see :func:`stable_dt`).
        reynolds_ratio: Inertial over viscous force, mu omega / xi_perp (sets the mass).
        base: "clamped": node 0 fixed at the origin and element 0 at the base angle (the usual
            PyElastica clamp; the rigid first element costs first-order accuracy in ds).
            "centred": element 0 pivots about its midpoint at the origin (nodes 0 and 1 driven,
            the rod starts ds/2 behind the base inside the body, whose node 0 is not counted).

    Returns:
        (mean thrust over the third period along swimmer_body +x [N], wall time [s]).
    """
    import elastica as ea
    from elastica.boundary_conditions import ConstraintBase
    from elastica.external_forces import NoForces

    fil, drag, act = scene.filament, scene.drag, scene.actuation
    length = fil.length_m
    stiffness = fil.stiffness_n_m2
    omega = act.angular_frequency_rad_s
    a0 = act.amplitude_rad
    if base not in ("clamped", "centred"):
        raise ValueError(f"base must be 'clamped' or 'centred', got {base!r}")
    centred = base == "centred"
    ds = length / (n_elements - 0.5) if centred else length / n_elements
    half = 0.5 * ds
    first_node = 1 if centred else 0
    mu = reynolds_ratio * drag.xi_perp_pa_s / omega
    area = math.pi * WIRE_RADIUS_M**2
    second_moment = math.pi * WIRE_RADIUS_M**4 / 4.0
    youngs = stiffness / second_moment
    stretch = 4.0 * stiffness / ds**2

    class DrivenAngleBC(ConstraintBase):
        """Node 0 fixed at the origin; element 0 rotated to a0 sin(omega t) about z."""

        def constrain_values(self, system, time) -> None:
            psi = a0 * math.sin(omega * time)
            c, s = math.cos(psi), math.sin(psi)
            if centred:
                system.position_collection[:, 0] = (-half * c, -half * s, 0.0)
                system.position_collection[:, 1] = (half * c, half * s, 0.0)
            else:
                system.position_collection[:, 0] = 0.0
            # Rows are d1 (normal), d2 (binormal = z), d3 (tangent).
            system.director_collection[:, :, 0] = np.array(
                [[-s, c, 0.0], [0.0, 0.0, 1.0], [c, s, 0.0]]
            )

        def constrain_rates(self, system, time) -> None:
            rate = a0 * omega * math.cos(omega * time)
            if centred:
                psi = a0 * math.sin(omega * time)
                normal = np.array([-math.sin(psi), math.cos(psi), 0.0])
                system.velocity_collection[:, 0] = -half * rate * normal
                system.velocity_collection[:, 1] = half * rate * normal
            else:
                system.velocity_collection[:, 0] = 0.0
            # Angular velocity rate * z, in the material frame (components on d1, d2, d3).
            system.omega_collection[:, 0] = np.array([0.0, rate, 0.0])

    class ResistiveForceTheory(NoForces):
        """RFT drag per node, f = -[xi_perp n n + xi_par t t] . v (paper eq. 1)."""

        def __init__(self, record: list[float]) -> None:
            super().__init__()
            self.record = record

        def apply_forces(self, system, time=0.0) -> None:
            tangents = system.tangents
            node_t = np.empty((3, system.n_elems + 1))
            node_t[:, 0] = tangents[:, 0]
            node_t[:, -1] = tangents[:, -1]
            node_t[:, 1:-1] = 0.5 * (tangents[:, 1:] + tangents[:, :-1])
            node_t /= np.linalg.norm(node_t, axis=0)
            lengths = system.lengths
            voronoi = np.empty(system.n_elems + 1)
            voronoi[0] = 0.5 * lengths[0]
            voronoi[-1] = 0.5 * lengths[-1]
            voronoi[1:-1] = 0.5 * (lengths[1:] + lengths[:-1])
            v = system.velocity_collection
            vt = np.sum(v * node_t, axis=0)
            force = -(drag.xi_perp_pa_s * (v - vt * node_t) + drag.xi_par_pa_s * vt * node_t)
            force *= voronoi
            system.external_forces[:] += force
            self.record.append(-float(np.sum(force[0, first_node:])))

    class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing):
        pass

    sim = Sim()
    rod = ea.CosseratRod.straight_rod(
        n_elements,
        np.array([-half if centred else 0.0, 0.0, 0.0]),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        n_elements * ds,
        WIRE_RADIUS_M,
        mu / area,
        youngs_modulus=youngs,
    )
    for k in range(3):
        rod.shear_matrix[k, k, :] = stretch
    # Rotational inertia large enough for the shear-rotation mode at dt_s (see docstring).
    inertia = max(4.0 * stretch * dt_s**2, mu * WIRE_RADIUS_M**2 / 4.0 * ds) * np.array(
        [1.0, 1.0, 2.0]
    )
    for k in range(3):
        rod.mass_second_moment_of_inertia[k, k, :] = inertia[k]
        rod.inv_mass_second_moment_of_inertia[k, k, :] = 1.0 / inertia[k]
    sim.append(rod)
    sim.constrain(rod).using(
        DrivenAngleBC,
        constrained_position_idx=(0, 1) if centred else (0,),
        constrained_director_idx=(0,),
    )
    record: list[float] = []
    sim.add_forcing_to(rod).using(ResistiveForceTheory, record=record)
    sim.finalize()
    stepper = ea.PositionVerlet()
    period = 2.0 * math.pi / omega
    steps_per_period = math.ceil(period / dt_s)
    dt = period / steps_per_period
    start = time.perf_counter()
    t = 0.0
    n_total = PERIODS * steps_per_period
    for _ in range(n_total):
        t = stepper.step(sim, t, dt)
        if not np.all(np.isfinite(rod.position_collection)):
            raise RuntimeError(f"PyElastica diverged at t = {t:.4f} s (dt = {dt:.2e} s)")
    wall = time.perf_counter() - start
    # The forcing is evaluated once per step (position Verlet: one force evaluation).
    forces = np.asarray(record[-steps_per_period:])
    return float(np.mean(forces)), wall


def _reference(scene: Scene) -> tuple[float, float]:
    """Converged nonlinear mean thrust [N] (n = 33, S = 128) and our fast run's time [s]."""
    ref = nonlinear.solve_periodic(scene, 33, 128, periodic_tolerance=1e-7).mean_force_n
    return ref, 0.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", type=int, nargs="+", default=[10, 20, 40])
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument(
        "--report-only", action="store_true", help="rewrite the .md/.png from the saved JSON"
    )
    args = parser.parse_args(argv)
    if args.report_only:
        result = json.loads((args.results / "pyelastica.json").read_text())
        _plot(result, args.results / "pyelastica.png")
        (args.results / "pyelastica.md").write_text(_markdown(result))
        return 0
    import elastica

    version = getattr(elastica, "__version__", None)
    if version is None:
        from importlib.metadata import version as pkg_version

        version = pkg_version("pyelastica")
    scene = paper_scene(1.31, 0.814)
    sys.stderr.write("reference (nonlinear n = 33, S = 128) ...\n")
    ref, _ = _reference(scene)
    ours = []
    for n, s in [(11, 12), (13, 16), (13, 24), (17, 24), (21, 32)]:
        times = []
        cpu = []
        for _ in range(5):
            t0 = time.perf_counter()
            c0 = time.process_time()
            force = nonlinear.solve_periodic(scene, n, s).mean_force_n
            cpu.append(time.process_time() - c0)
            times.append(time.perf_counter() - t0)
        ours.append(
            {
                "n_points": n,
                "steps_per_period": s,
                "mean_force_n": force,
                "relative_error": abs(force / ref - 1.0),
                "wall_time_s": float(np.median(times)),
                "cpu_time_s": float(np.median(cpu)),
            }
        )
    def peer_run(n: int, eps: float, base: str) -> dict:
        dt = stable_dt(scene, n, reynolds_ratio=eps)
        sys.stderr.write(f"PyElastica {base}, {n} elements, eps = {eps}, dt = {dt:.2e} s ...\n")
        c0 = time.process_time()
        force, wall = run_pyelastica(scene, n, dt, reynolds_ratio=eps, base=base)
        row = {
            "base": base,
            "n_elements": n,
            "reynolds_ratio": eps,
            "dt_s": dt,
            "mean_force_n": force,
            "relative_error": abs(force / ref - 1.0),
            "signed_error": force / ref - 1.0,
            "wall_time_s": wall,
            "cpu_time_s": time.process_time() - c0,
        }
        sys.stderr.write(f"  error {row['signed_error']:+.2e}, {row['cpu_time_s']:.1f} s CPU\n")
        return row

    peers = [peer_run(n, REYNOLDS_RATIO, "centred") for n in args.elements]
    clamped = [peer_run(n, REYNOLDS_RATIO, "clamped") for n in sorted(args.elements)[:2]]
    # Inertia check: the same rod at three Reynolds-like ratios (the bias is linear in eps).
    n_check = sorted(args.elements)[min(1, len(args.elements) - 1)]
    inertia = [peer_run(n_check, eps, "centred") for eps in (0.001, REYNOLDS_RATIO, 0.01)]
    result = {
        "scene": {"amplitude_rad": 0.814, "dimensionless_length": scene.dimensionless_length},
        "pyelastica_version": version,
        "reynolds_ratio": REYNOLDS_RATIO,
        "periods": PERIODS,
        "reference_mean_force_n": ref,
        "ours": ours,
        "pyelastica": peers,
        "pyelastica_clamped": clamped,
        "inertia_check": inertia,
    }
    args.results.mkdir(parents=True, exist_ok=True)
    _plot(result, args.results / "pyelastica.png")
    (args.results / "pyelastica.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.results / "pyelastica.md").write_text(_markdown(result))
    return 0


def _plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    ours = result["ours"]
    peers = result["pyelastica"]
    ax.loglog([r["cpu_time_s"] for r in ours], [r["relative_error"] for r in ours], "o-",
              label="ours: Chebyshev + Radau IIA")
    ax.loglog([r["cpu_time_s"] for r in peers], [r["relative_error"] for r in peers], "s-",
              label=f"PyElastica {result['pyelastica_version']} (Cosserat, explicit), centred")
    clamped = result["pyelastica_clamped"]
    ax.loglog([r["cpu_time_s"] for r in clamped], [r["relative_error"] for r in clamped], "^--",
              label="PyElastica, clamped first element")
    for r in peers + clamped:
        ax.annotate(f"{r['n_elements']} el.", (r["cpu_time_s"], r["relative_error"]), fontsize=8)
    ax.set_xlabel("CPU time per prediction [s]")
    ax.set_ylabel("relative error of <F> vs converged nonlinear")
    ax.set_title("a0 = 0.814, calL = 2.2")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _markdown(result: dict) -> str:
    lines = [
        "# PyElastica peer vs our nonlinear solver",
        "",
        f"Scene: paper tail, a0 = 0.814 rad, calL = {result['scene']['dimensionless_length']:.2f}."
        f" Reference: our nonlinear solver at n = 33, S = 128 (<F> = "
        f"{result['reference_mean_force_n']:.6e} N). PyElastica {result['pyelastica_version']},"
        f" Reynolds-like ratio mu omega / xi_perp = {result['reynolds_ratio']} unless stated, "
        f"{result['periods']} periods from rest (the last measured), step at half the explicit "
        "bending limit. Measured in one run; CPU times (the machine was shared, so wall times "
        "vary).",
        "",
        "| solver | resolution | <F> [N] | signed error | CPU time [s] | wall time [s] |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["ours"]:
        err = r["mean_force_n"] / result["reference_mean_force_n"] - 1.0
        lines.append(
            f"| ours (median of 5) | n = {r['n_points']}, S = {r['steps_per_period']} | "
            f"{r['mean_force_n']:.6e} | {err:+.1e} | {r['cpu_time_s']:.3f} | "
            f"{r['wall_time_s']:.3f} |"
        )
    for label, rows in (("PyElastica, centred pivot", result["pyelastica"]),
                        ("PyElastica, clamped element", result["pyelastica_clamped"])):
        for r in rows:
            lines.append(
                f"| {label} | {r['n_elements']} elements, dt = {r['dt_s']:.1e} s | "
                f"{r['mean_force_n']:.6e} | {r['signed_error']:+.1e} | {r['cpu_time_s']:.1f} | "
                f"{r['wall_time_s']:.1f} |"
            )
    lines += ["", "Inertia check (centred pivot, Reynolds-like ratio varied):", ""]
    lines.append("| mu omega / xi_perp | elements | dt [s] | signed error | CPU time [s] |")
    lines.append("|---|---|---|---|---|")
    for r in result["inertia_check"]:
        lines.append(
            f"| {r['reynolds_ratio']} | {r['n_elements']} | {r['dt_s']:.1e} | "
            f"{r['signed_error']:+.1e} | {r['cpu_time_s']:.1f} |"
        )
    check = result["inertia_check"]
    slope, intercept = np.polyfit(
        [r["reynolds_ratio"] for r in check], [r["signed_error"] for r in check], 1
    )
    lines += [
        "",
        f"Inertia bias: {100 * slope * 0.01:+.2f} % per 0.01 of mu omega / xi_perp; extrapolated "
        f"to zero inertia the {check[0]['n_elements']}-element rod is at {intercept:+.1e} (its "
        "discretization error). The small errors of single PyElastica runs partly come from "
        "this positive inertia bias cancelling the negative discretization error.",
    ]
    best = min(result["ours"], key=lambda r: r["cpu_time_s"])
    peer = min(result["pyelastica"], key=lambda r: r["relative_error"])
    equal = [r for r in result["ours"] if r["relative_error"] <= peer["relative_error"]]
    fastest_equal = min(equal, key=lambda r: r["cpu_time_s"]) if equal else None
    lines += [""]
    if fastest_equal is not None:
        lines.append(
            f"At equal or better error: PyElastica's most accurate run ({peer['cpu_time_s']:.1f} s"
            f" CPU, error {peer['relative_error']:.1e}) vs our fastest run at least as accurate "
            f"({fastest_equal['cpu_time_s']:.3f} s, error {fastest_equal['relative_error']:.1e}):"
            f" {peer['cpu_time_s'] / fastest_equal['cpu_time_s']:.0f}x faster."
        )
    lines.append(
        f"Our cheapest run overall: {best['cpu_time_s']:.3f} s CPU at error "
        f"{best['relative_error']:.1e}."
    )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
