"""robochlam campaign on the command line: make a virtual campaign, analyse it, errors."""

import json

import pytest

from robochlam_nodes.cli import main as cli

pytestmark = pytest.mark.slow  # each module builds campaigns of virtual sweeps


def test_make_virtual_then_analyse_prints_chi2_peak_and_writes_the_report(tmp_path, capsys):
    virtual, out = tmp_path / "virtual", tmp_path / "out"
    code = cli.main(["campaign", "--make-virtual", str(virtual), "--lengths", "0.2",
                     "--frequencies", "3", "--wires", "D0.61", "--out", str(out), "--jobs", "1",
                     "--no-fit"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "virtual campaign: point 3/3" in captured.err
    assert "bags 1/1 (0 cached), 3 conditions" in captured.err
    assert "L20_D0.61_a0.814: 3 conditions, chi2/n nonlinear" in captured.out
    assert "1 task(s) run, 0 from the cache" in captured.out
    assert (out / "fig2_collapse.png").is_file()
    assert cli.main(["campaign", str(virtual), "--out", str(out), "--json", "--no-fit"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["tasks"] == {"ran": 0, "cached": 1}
    assert summary["engine"]["name"] == "pool"


def test_a_campaign_without_source_or_out_is_an_error_line(tmp_path, capsys):
    assert cli.main(["campaign"]) == 1
    assert "ERROR: give a campaign FILE|DIR, or --make-virtual DIR" in capsys.readouterr().err
    assert cli.main(["campaign", str(tmp_path)]) == 1
    assert "ERROR: --out is required" in capsys.readouterr().err
    assert cli.main(["campaign", str(tmp_path), "--out", str(tmp_path / "o")]) == 1
    assert "holds neither campaign.yaml nor sweep folders" in capsys.readouterr().err
    bad = tmp_path / "c.yaml"
    bad.write_text("datasets:\n  - name: a\n    tail: {length_m: 0.2}\n    bags: [nope]\n")
    assert cli.main(["campaign", str(bad), "--out", str(tmp_path / "o")]) == 1
    assert "datasets[0]: bag" in capsys.readouterr().err
