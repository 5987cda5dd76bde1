"""The fault classes of bench/faults.py and bench/faults_bags.py, loaded for the tests (one
implementation for both)."""

import importlib.util
import sys
from pathlib import Path

_BENCH = Path(__file__).resolve().parents[1] / "bench"


def load(script: str = "faults"):
    """The bench/<script>.py module (bench/faults.py by default)."""
    name = f"robochlam_bench_{script}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _BENCH / f"{script}.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
