"""Node processes import only what they use: no OpenCV outside the camera path, no scipy.stats."""

import subprocess
import sys

import pytest

#: Node module -> heavy modules it must not import (each node runs in a process of its own).
LEAN = {
    "monitor_node": ("cv2", "scipy", "matplotlib"),
    "comparator_node": ("cv2", "scipy", "matplotlib"),
    "strain_gauge_node": ("cv2", "scipy.stats", "matplotlib"),
    "actuator_node": ("cv2", "scipy.stats", "matplotlib"),
    "model_node": ("cv2", "scipy.stats", "scipy.signal", "matplotlib"),
}


@pytest.mark.slow
@pytest.mark.parametrize("module", sorted(LEAN))
def test_node_module_does_not_import_modules_it_does_not_use(module):
    code = (
        f"import sys, robochlam_nodes.nodes.{module}\n"
        f"print(' '.join(m for m in {LEAN[module]!r} if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=100, check=True
    ).stdout.strip()
    assert out == "", f"{module} imports {out}"


def test_package_names_still_resolve_lazily():
    import robochlam_nodes.vision as vision

    assert vision.TailTracker.__module__ == "robochlam_nodes.vision.tracker"
    with pytest.raises(AttributeError):
        _ = vision.NoSuchName


def test_the_run_command_loads_no_offline_tool_into_the_supervising_process():
    code = (
        "import sys\n"
        "from robochlam_nodes.cli.main import build_parser, selected_command\n"
        "assert selected_command(['--dds', 'loopback', 'run', '--duration', '1']) == 'run'\n"
        "parser, modules = build_parser(only='run')\n"
        "assert set(modules) == {'run'}\n"
        "parser.parse_known_args(['run', '--duration', '1'])\n"
        "heavy = ('cv2', 'scipy', 'matplotlib', 'robochlam_nodes.view.web', 'rosbags')\n"
        "print(' '.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=100, check=True
    ).stdout.strip()
    assert out == "", f"robochlam run imports {out}"
