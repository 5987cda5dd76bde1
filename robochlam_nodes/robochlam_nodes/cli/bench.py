"""Run the benchmarks under bench/ (each script's ``main(argv)``) and refresh bench/results/.

``robochlam bench list`` names them; ``robochlam bench NAME [options]`` runs one with its own
options (``robochlam bench NAME --help``); ``robochlam bench all`` runs every one with defaults.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from robochlam_nodes.errors import RobochlamError
from robochlam_nodes.paths import repo_root


def bench_dir() -> Path:
    """The bench/ folder of the source checkout."""
    root = repo_root()
    if root is None or not (root / "bench").is_dir():
        raise RobochlamError("bench/ not found: benchmarks run from a source checkout")
    return root / "bench"


def available() -> dict[str, Path]:
    """Benchmark name -> script, for every bench/*.py that defines ``main``."""
    out = {}
    for path in sorted(bench_dir().glob("*.py")):
        if not path.name.startswith("_") and "def main(" in path.read_text():
            out[path.stem] = path
    return out


def _load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"robochlam_bench_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise RobochlamError(f"cannot load benchmark {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robochlam bench``."""
    parser.add_argument("name", help="benchmark name, 'list' or 'all'")
    parser.add_argument("options", nargs=argparse.REMAINDER, help="options for the benchmark")


def run(args: argparse.Namespace) -> int:
    """Run one benchmark (or all); returns the worst exit code."""
    benches = available()
    if args.name == "list":
        for name, path in benches.items():
            print(f"{name:20s} {path}")
        return 0
    if args.name == "all":
        names = list(benches)
    elif args.name in benches:
        names = [args.name]
    else:
        raise RobochlamError(
            f"unknown benchmark {args.name!r}; available: {', '.join(benches) or 'none'}"
        )
    worst = 0
    # Benchmarks import their sibling scripts (peers, shared helpers) by name.
    sys.path.insert(0, str(bench_dir()))
    try:
        for name in names:
            print(f"== bench {name}", file=sys.stderr, flush=True)
            options = list(args.options) if len(names) == 1 else []
            worst = max(worst, int(_load(benches[name]).main(options) or 0))
    finally:
        sys.path.remove(str(bench_dir()))
    return worst
