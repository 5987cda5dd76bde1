"""The set-up says what it does: one line per stage with its elapsed time (Makefile, scripts/)."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
STAGE = ROOT / "scripts" / "setup-stage"
LINE = re.compile(
    r"^\[robochlam setup\] (?P<name>.+): (?P<what>done|FAILED \(exit \d+\)) in \d+\.\d s$"
)


def _stage(*command: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(STAGE), "a stage", *command], capture_output=True, text=True, timeout=30, check=False
    )


def test_a_stage_names_itself_then_says_it_is_done_and_how_long_it_took() -> None:
    run = _stage("true")
    assert run.returncode == 0
    lines = run.stderr.splitlines()
    assert lines[0] == "[robochlam setup] a stage ..."
    match = LINE.match(lines[-1])
    assert match and match["name"] == "a stage" and match["what"] == "done", lines


def test_a_failing_stage_says_so_and_keeps_its_exit_code() -> None:
    run = _stage("bash", "-c", "exit 3")
    assert run.returncode == 3
    match = LINE.match(run.stderr.splitlines()[-1])
    assert match and match["what"] == "FAILED (exit 3)", run.stderr


def test_every_stage_of_make_setup_goes_through_the_stage_line() -> None:
    # A dry run with every target out of date: the commands make would run, none executed.
    run = subprocess.run(
        ["make", "-n", "-B", "setup"], cwd=ROOT, capture_output=True, text=True, timeout=60,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    staged = re.findall(r'setup-stage "([^"]+)"', run.stdout)
    for stage in ("Python packages", "colcon workspace", "firmware"):
        assert any(name.startswith(stage) for name in staged), (stage, staged)
