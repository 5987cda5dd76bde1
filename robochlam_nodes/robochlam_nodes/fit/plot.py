"""The figure of a fit: thrust per condition, and the bending wave's amplitude and phase along s."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from robochlam_nodes.fit.data import prediction_harmonics
from robochlam_nodes.fit.fitter import FitResult


def write_figure(result: FitResult, path: str | Path) -> Path:
    """Write a PNG of the fit (data with 1-sigma bars, fitted model lines), atomically.

    Panels: (a) period-mean thrust minus the fitted gauge offset vs omega, measured and fitted
    (and the nominal tail's prediction); (b) |H(s)| / L and (c) arg H(s) of the shape's first
    harmonic, measured (points) and fitted (lines), one colour per condition.

    Args:
        result: The fit.
        path: Output PNG path.

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from robochlam_nodes.ehd.methods import entry

    out = Path(path)
    length = result.nominal.filament.length_m
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    conds = result.conditions
    omega = np.array([c.data.angular_frequency_rad_s for c in conds])
    meas = np.array([c.data.thrust_mean_n for c in conds]) - result.offset.value
    sig = np.array([c.data.thrust_sigma_n for c in conds])
    fitted = np.array([c.prediction.mean_force_n for c in conds])
    nominal = []
    for c in conds:
        scene = result.nominal.scene_under(c.data.actuation())
        nominal.append(entry("linear")(scene).mean_force_n)
    ax = axes[0]
    ax.errorbar(omega, meas * 1e3, yerr=sig * 1e3, fmt="ko", capsize=3,
                label="measured - fitted offset")
    ax.plot(omega, fitted * 1e3, "rs--", label=f"fit ({result.method})")
    ax.plot(omega, np.array(nominal) * 1e3, "b^:", label="nominal tail (linear)")
    ax.set_xlabel("omega [rad/s]")
    ax.set_ylabel("period-mean thrust [mN]")
    ax.set_title("thrust")
    ax.legend(fontsize=8)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, c in enumerate(conds):
        color = colors[k % len(colors)]
        s_fine = np.linspace(0.0, length, 60)
        model = prediction_harmonics(c.prediction, s_fine)
        label = f"omega={c.data.angular_frequency_rad_s:.3g}, calL={c.dimensionless_length:.2f}"
        axes[1].plot(s_fine / length, np.abs(model) / length, color=color, label=label)
        axes[2].plot(s_fine[1:] / length, np.unwrap(np.angle(model[1:])), color=color)
        if c.data.shapes is not None:
            h = c.data.shapes
            err = np.hypot(h.sigma_re_m, h.sigma_im_m) / np.sqrt(2.0)
            axes[1].errorbar(h.s_m / length, np.abs(h.value_m) / length, yerr=err / length,
                             fmt="o", color=color, capsize=2)
            ref = prediction_harmonics(c.prediction, h.s_m)
            phase = np.angle(h.value_m / ref) + np.interp(
                h.s_m, s_fine[1:], np.unwrap(np.angle(model[1:])))
            axes[2].errorbar(h.s_m / length, phase, yerr=err / np.maximum(np.abs(h.value_m),
                             1e-12), fmt="o", color=color, capsize=2)
    axes[1].set_xlabel("s / L")
    axes[1].set_ylabel("|H| / L (first harmonic of y)")
    axes[1].set_title("bending-wave amplitude")
    axes[1].legend(fontsize=8)
    axes[2].set_xlabel("s / L")
    axes[2].set_ylabel("arg H [rad]")
    axes[2].set_title("bending-wave phase")
    a, xi = result.stiffness, result.xi_perp
    fig.suptitle(f"fit: A = {a.value:.4g} +- {a.uncertainty:.2g} N m^2, xi_perp = "
                 f"{xi.value:.4g} +- {xi.uncertainty:.2g} Pa s, offset = "
                 f"{result.offset.value:.2g} +- {result.offset.uncertainty:.1g} N "
                 f"(chi^2/dof = {result.chi2:.1f}/{result.dof})")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=out.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=100)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
