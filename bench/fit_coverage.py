"""Coverage of the fit's uncertainties: many synthetic records with known truth and noise.

Each record (:func:`robochlam_nodes.fit.synthetic.synthetic_record`) is what a bag holds, made
from a known truth (tail 3 % stiffer than nominal, oil 5 % less viscous) under four conditions
(a0 = 0.435, omega = 0.8, 1.31, 2.6, 5.24 rad/s), each started from phase 0 and run two settle
periods plus the averaged cycles; rests of 3 s before, between and after them; the gauge
sampled at 200 Hz with white noise and a gauge offset of 2e-5 N, the shapes 16 times a period
with 3e-4 m of lateral noise per point. Its streams are reduced by the bag's own data path (period
means with the samples' measured noise, shape harmonics, rests as no-load readings) and fitted
(``fit_data``, closed-form linear model, the model that made the data: no model error). Each
record has independent noise.

Cases (``--bags`` records each):

* ``1 %``: gauge noise 1 % of the largest mean thrust per sample, 4 cycles;
* ``3 %``: the same at 3 %;
* ``1 cycle``: 1 % noise, one averaged cycle per condition;
* ``drift``: 1 % noise, 4 cycles, the gauge drifting 1e-6 N/s; fitted with the rests (offset and
  drift as nuisance parameters), and without them, its drift unstated (constant offset only:
  what the fit did before it carried a provisional zero), for comparison;
* ``no rests``: a bag of provisional thrust (no rest, no end tare): 1 % noise, 4 cycles, each
  record's gauge drifting at a rate drawn from N(0, spec^2), spec = 1e-6 N/s, the rate its
  gauge states; the zero's 1-sigma spec t_mid per condition (as the gauge's readings carry it)
  enters the fit as the zero nuisance;
* ``1 condition, no rests``: what ``run --record`` records: one condition (omega 1.31 rad/s,
  8 cycles after 10 s), the offset held at 0 (the start zero), that zero off by a draw of its
  standard error (a 1 s tare: noise / sqrt(200)) and drifting at a rate drawn as above.

Reported per case: the fraction of 1-sigma and 1.96-sigma intervals that hold the truth for A and
xi_perp (68.3 % / 95 % expected; with n records the binomial 1-sigma of a fraction is
sqrt(p (1 - p) / n): 4.7 % / 2.2 % at n = 100), the median u(A)/A, the mean bias of A in units of
its uncertainty, the median A-xi_perp correlation and the fitted drift.

Writes bench/results/fit_coverage.{md,json,png}.

    python bench/fit_coverage.py [--bags 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "robochlam_nodes"))

from robochlam_nodes.analysis.tail import TailDescription, paper_tail  # noqa: E402
from robochlam_nodes.ehd.methods import predict  # noqa: E402
from robochlam_nodes.ehd.scene import Drag, Filament  # noqa: E402
from robochlam_nodes.fit.fitter import FitResult, fit_data  # noqa: E402
from robochlam_nodes.fit.synthetic import synthetic_record  # noqa: E402

RESULTS = ROOT / "bench" / "results"
ACTUATIONS = [(0.435, w) for w in (0.8, 1.31, 2.6, 5.24)]
OFFSET_N = 2e-5
DRIFT_N_PER_S = 1e-6
Z95 = 1.959964


def progress(msg: str) -> None:
    print(f"[bench fit_coverage {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def truth_and_nominal() -> tuple[TailDescription, TailDescription]:
    nominal = paper_tail()
    truth = TailDescription(
        Filament(nominal.filament.length_m, nominal.filament.stiffness_n_m2 * 1.03),
        Drag(nominal.drag.xi_perp_pa_s * 0.95, nominal.drag.xi_par_pa_s * 0.95), "truth")
    return truth, nominal


def one_case(name: str, bags: int, seed: int, noise_fraction: float, cycles: int,
             drift: float | None, with_rests: bool = True, spec: float = 0.0,
             actuations: list[tuple[float, float]] | None = None,
             model: str = "linear") -> dict:
    """One case: ``drift`` [N/s] fixed, or drawn per record from N(0, spec^2) when None.

    ``model`` "periodic": the data from the periodic solver at 1e-6, fitted with ``auto`` at
    the fit's default tolerance (its chosen resolution's error a systematic of the fit).
    """
    truth, nominal = truth_and_nominal()
    acts = ACTUATIONS if actuations is None else actuations
    one = len(acts) == 1
    largest = max(abs(predict(truth.scene(a0, w), method="linear").mean_force_n)
                  for a0, w in acts)
    noise = noise_fraction * largest
    # One condition: the offset is the start tare's, off by its standard error (1 s at 200 Hz).
    tare_sigma = noise / np.sqrt(200.0) if one else 0.0
    true = {"a": truth.filament.stiffness_n_m2, "xi": truth.drag.xi_perp_pa_s}
    pulls: dict[str, list[float]] = {"a": [], "xi": []}
    rel_u, corr, drifts, drift_pulls, reduced, t0 = [], [], [], [], [], time.process_time()
    thrust_pulls: list[float] = []
    shape_pulls: list[float] = []
    for k in range(bags):
        rng = np.random.default_rng([seed, k])
        rate = float(rng.normal(0.0, spec)) if drift is None else drift
        offset = float(rng.normal(0.0, tare_sigma)) if one else OFFSET_N
        data = synthetic_record(truth, acts, rng, cycles=cycles, gauge_noise_n=noise,
                                offset_n=offset, drift_n_per_s=rate, rests=with_rests,
                                drift_spec_n_per_s=spec, zero_sigma_n=tare_sigma,
                                rest_s=10.0 if one else 3.0, method=model,
                                tolerance=1e-6 if model == "periodic" else None)
        res: FitResult = fit_data(data, nominal, method="linear" if model == "linear" else "auto",
                                  fit_offset=not one)
        if model != "linear":
            thrust_pulls.extend(c.thrust_pull for c in res.conditions)
            shape_pulls.extend(p for c in res.conditions for p in c.shape_pulls)
        for key, est in (("a", res.stiffness), ("xi", res.xi_perp)):
            pulls[key].append((est.value - true[key]) / est.uncertainty)
        rel_u.append(res.stiffness.uncertainty / res.stiffness.value)
        corr.append(res.stiffness_xi_perp_correlation)
        reduced.append(res.chi2 / res.dof)
        if res.drift is not None:
            drifts.append(res.drift.value)
            drift_pulls.append((res.drift.value - rate) / res.drift.uncertainty)
    cpu = time.process_time() - t0
    out = {
        "case": name, "bags": bags, "gauge_noise_n": noise, "noise_fraction": noise_fraction,
        "cycles": cycles, "true_drift_n_per_s": drift, "rests": with_rests,
        "drift_spec_n_per_s": spec, "conditions": len(acts),
        "median_relative_u_a": float(np.median(rel_u)),
        "median_reduced_chi2": float(np.median(reduced)),
        "median_correlation_a_xi": float(np.median(corr)),
        "cpu_s": cpu, "pulls": pulls, "model": model,
        "rms_thrust_pull": (float(np.sqrt(np.mean(np.square(thrust_pulls))))
                            if thrust_pulls else None),
        "rms_shape_pull": (float(np.sqrt(np.mean(np.square(shape_pulls))))
                           if shape_pulls else None),
    }
    for key in ("a", "xi"):
        p = np.abs(np.array(pulls[key]))
        out[f"coverage68_{key}"] = float(np.mean(p <= 1.0))
        out[f"coverage95_{key}"] = float(np.mean(p <= Z95))
        out[f"mean_pull_{key}"] = float(np.mean(pulls[key]))
    out["median_fitted_drift_n_per_s"] = float(np.median(drifts)) if drifts else None
    out["drift_coverage68"] = float(np.mean(np.abs(drift_pulls) <= 1.0)) if drifts else None
    progress(f"{name}: 68 % A {out['coverage68_a']:.2f} xi {out['coverage68_xi']:.2f}, 95 % A "
             f"{out['coverage95_a']:.2f} xi {out['coverage95_xi']:.2f}, u(A)/A "
             f"{out['median_relative_u_a']:.2%}, mean pull A {out['mean_pull_a']:+.2f} "
             f"({cpu:.0f} s CPU)")
    return out


def figure(cases: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    grid = np.linspace(-4, 4, 200)
    ax = axes[0]
    for case in cases:
        pulls = np.array(case["pulls"]["a"])
        ax.hist(np.clip(pulls, -4, 4), bins=np.linspace(-4, 4, 17), density=True,
                histtype="step", label=case["case"])
    ax.plot(grid, np.exp(-0.5 * grid**2) / np.sqrt(2 * np.pi), "k--", label="unit Gaussian")
    ax.set_xlabel("pull of A: (fitted - true) / uncertainty")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    ax = axes[1]
    x = np.arange(len(cases))
    for j, (key, label) in enumerate((("coverage68_a", "68 %: A"), ("coverage68_xi", "68 %: xi"),
                                      ("coverage95_a", "95 %: A"),
                                      ("coverage95_xi", "95 %: xi"))):
        ax.bar(x + 0.2 * (j - 1.5), [c[key] for c in cases], width=0.2, label=label)
    for level in (0.683, 0.95):
        ax.axhspan(level - 0.05, level + 0.05, color="grey", alpha=0.2)
    ax.set_xticks(x, [c["case"] for c in cases], fontsize=8)
    ax.set_ylim(0.4, 1.05)
    ax.set_ylabel("fraction of intervals holding the truth")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", type=int, default=60, help="records per case (>= 50)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results directory")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    cases = [
        one_case("1 %", args.bags, 1, 0.01, 4, 0.0),
        one_case("3 %", args.bags, 2, 0.03, 4, 0.0),
        one_case("1 cycle", args.bags, 3, 0.01, 1, 0.0),
        one_case("drift", args.bags, 4, 0.01, 4, DRIFT_N_PER_S),
        one_case("drift, no rests, unstated", args.bags, 4, 0.01, 4, DRIFT_N_PER_S,
                 with_rests=False),
        one_case("no rests", args.bags, 5, 0.01, 4, None, with_rests=False,
                 spec=DRIFT_N_PER_S),
        one_case("1 condition, no rests", args.bags, 6, 0.01, 8, None, with_rests=False,
                 spec=DRIFT_N_PER_S, actuations=[(0.435, 1.31)]),
        one_case("periodic model", args.bags, 7, 0.01, 4, 0.0, model="periodic"),
    ]
    report = {"machine": platform.platform(), "python": platform.python_version(),
              "offset_n": OFFSET_N, "actuations": ACTUATIONS, "cases": cases}
    (args.out / "fit_coverage.json").write_text(json.dumps(report, indent=1))
    figure(cases, args.out / "fit_coverage.png")
    lines = [
        "# Fit coverage: synthetic records with known truth",
        "",
        f"`python bench/fit_coverage.py --bags {args.bags}` ({platform.platform()}). "
        f"{args.bags} records per case, independent noise; truth A 3 % above nominal, xi_perp "
        "5 % below; four conditions (omega 0.8-5.24 rad/s, a0 0.435; '1 condition': omega 1.31 "
        "only, its offset held at 0); gauge offset 2e-5 N; "
        "linear model (no model error). Coverage: fraction of intervals holding the truth "
        f"(binomial 1-sigma at n = {args.bags}: "
        f"{np.sqrt(0.683 * 0.317 / args.bags):.1%} at 68 %, "
        f"{np.sqrt(0.95 * 0.05 / args.bags):.1%} at 95 %).",
        "",
        "| case | gauge noise [N] | cycles | 68 % A | 68 % xi | 95 % A | 95 % xi | median u(A)/A "
        "| mean pull A | median corr(A, xi) | median chi2/dof | fitted drift [N/s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cases:
        if c["median_fitted_drift_n_per_s"] is not None:
            drift = (f"{c['median_fitted_drift_n_per_s']:.3g} (true "
                     f"{c['true_drift_n_per_s']:g})")
        elif c["true_drift_n_per_s"] is None:
            drift = f"not fitted (true ~ N(0, {c['drift_spec_n_per_s']:g}^2), stated)"
        else:
            drift = "-"
        lines.append(
            f"| {c['case']} | {c['gauge_noise_n']:.2g} | {c['cycles']} | "
            f"{c['coverage68_a']:.0%} | {c['coverage68_xi']:.0%} | {c['coverage95_a']:.0%} | "
            f"{c['coverage95_xi']:.0%} | {c['median_relative_u_a']:.2%} | "
            f"{c['mean_pull_a']:+.2f} | {c['median_correlation_a_xi']:+.3f} | "
            f"{c['median_reduced_chi2']:.2f} | {drift} |")
    for c in cases:
        if c["rms_thrust_pull"] is not None:
            lines += ["", f"'{c['case']}': data from the periodic solver at 1e-6, fitted with "
                      "auto (its chosen resolution's error a systematic): rms pull of the "
                      f"thrusts {c['rms_thrust_pull']:.2f}, of the shape harmonics "
                      f"{c['rms_shape_pull']:.2f} (1 expected)."]
    lines += ["", "![coverage](fit_coverage.png)", ""]
    (args.out / "fit_coverage.md").write_text("\n".join(lines))
    progress(f"wrote {args.out / 'fit_coverage.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
