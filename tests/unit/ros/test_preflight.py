"""`robochlam run`'s checks before any node starts: one clear line per bad input."""

import pytest

from robochlam_nodes.cli import main as cli
from robochlam_nodes.ros.preflight import PreflightError, check_params_file, check_run


@pytest.mark.parametrize(
    ("content", "text"),
    [
        (b"/robochlam/model:\n  ros__parameters:\n    length_m: .nan\n", "length_m is nan"),
        (b"/robochlam/model:\n  ros__parameters:\n    v: [1.0, .inf]\n", "v[1] is inf"),
        (bytes(range(256)), "is not a text (YAML) file"),
        (b"a: [1, 2\n", "is not valid YAML"),
        (b"- 1\n", "must map node names"),
        (b"/robochlam/model:\n  length_m: 0.2\n", "must hold a ros__parameters mapping"),
    ],
)
def test_a_bad_params_file_is_refused_naming_the_file_and_the_problem(tmp_path, content, text):
    path = tmp_path / "p.yaml"
    path.write_bytes(content)
    with pytest.raises(PreflightError, match=r"p\.yaml") as exc:
        check_params_file(path)
    assert text in str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_good_params_file_and_a_new_record_folder_pass(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/robochlam/model:\n  ros__parameters:\n    length_m: 0.2\n    on: true\n")
    check_run([path], tmp_path / "new_bag", 10.0)


def test_an_existing_record_folder_is_refused_before_anything_starts(tmp_path, capsys):
    (tmp_path / "bag").mkdir()
    assert cli.main(["run", "--record", str(tmp_path / "bag")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("ERROR: --record") and "already exists" in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("value", ["nan", "inf", "0", "-3"])
def test_duration_is_bounded(value, capsys):
    assert cli.main(["run", "--duration", value]) == 1
    assert capsys.readouterr().err.startswith("ERROR: --duration must be > 0 s")
