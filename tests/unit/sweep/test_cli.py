"""``robochlam sweep``: a short run through the dispatcher, and clear errors for bad arguments."""

import json
import math

import pytest

from robochlam_nodes.cli.main import main


@pytest.mark.slow
def test_sweep_command_runs_a_calL_range_and_prints_the_summary(tmp_path, capsys):
    tail = tmp_path / "tail.yaml"
    tail.write_text("length_m: 0.2\nstiffness_n_m2: 6.1e-4\nxi_perp_pa_s: 6.82\n"
                    "xi_par_pa_s: 3.47\n")
    out = tmp_path / "sweep"
    code = main(["sweep", "--tail", str(tail), "--calL-range", "2.6:3.0:2", "--out", str(out),
                 "--cycles", "2", "--tare-s", "0.5", "--no-figures", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    ells = [r["dimensionless_length"] for r in summary["points"]]
    assert ells == pytest.approx([2.6, 3.0], rel=1e-9)
    assert "point 2/2" in captured.err
    assert (out / "summary.json").exists() and summary["figures"] == []


@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--omegas", "1,abc"], "'abc' is not a number"),
     (["--calL-range", "1:2"], "a:b:n"),
     (["--omegas", "1", "--amplitude", "3"], "amplitude_rad must be in"),
     (["--omegas", "1", "--cycles", "0"], "cycles must be"),
     (["--omegas", "1", "--rig", "/nonexistent/rig.yaml"], "rig.yaml"),
     (["--omegas", "1", "--tail", "/nonexistent/tail.yaml"], "cannot read tail description")],
)
def test_bad_arguments_give_a_clear_error(tmp_path, capsys, argv, needle):
    code = main(["sweep", *argv, "--out", str(tmp_path / "x")])
    assert code == 1
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_omegas_and_calL_range_are_mutually_exclusive(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--omegas", "1", "--calL-range", "1:2:2", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "not allowed with" in capsys.readouterr().err


@pytest.mark.slow
def test_analyze_of_a_sweeps_bag_gives_the_sweeps_means_per_condition(tmp_path, capsys):
    # Issue 23: the default protocol at calL 1.5 (period 22 s, ~1e-4 N of drift accumulated by
    # the averaged window) gave +40 % in analyze (provisional samples) against -2.4 % in the
    # sweep's summary (drift-corrected), and a 2.5 point lost its first cycle to the RUNNING
    # stamp falling one command after the wrap.
    out = tmp_path / "sweep"
    assert main(["sweep", "--calL-range", "1.5:3:4", "--out", str(out), "--no-figures",
                 "--json"]) == 0
    sweep = json.loads(capsys.readouterr().out)
    bag = out / sweep["segments"][0]
    assert main(["analyze", str(bag), "--out", str(tmp_path / "report"), "--json"]) == 0
    analysis = json.loads(capsys.readouterr().out)
    assert len(analysis["conditions"]) == len(sweep["points"]) == 4
    for point, cond in zip(sweep["points"], analysis["conditions"], strict=True):
        assert cond["thrust_source"].startswith("corrected trial")
        assert cond["cycles"] == point["cycles"] == 3
        combined = math.hypot(point["measured_mean_force_uncertainty_n"],
                              cond["measured_mean_force_uncertainty_n"])
        assert abs(cond["measured_mean_force_n"] - point["measured_mean_force_n"]) < combined
        # one implementation over the same samples: equal to rounding
        assert cond["measured_mean_force_n"] == pytest.approx(point["measured_mean_force_n"],
                                                              rel=1e-6)
        assert cond["measured_mean_force_uncertainty_n"] == pytest.approx(
            point["measured_mean_force_uncertainty_n"], rel=1e-6)
        assert cond["relative_mean_residual"] == pytest.approx(point["relative_residual"],
                                                               abs=1e-3)
        # its two parts: the samples' noise and the zero error of the trial's tares
        assert math.hypot(cond["measured_mean_force_statistical_n"],
                          cond["measured_mean_force_systematic_n"]) == pytest.approx(
            cond["measured_mean_force_uncertainty_n"])
        assert cond["measured_mean_force_systematic_n"] > 0.0
        assert cond["cycle_scatter_exceeds_noise"] is False
