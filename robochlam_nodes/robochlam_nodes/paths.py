"""Where the package's data files are, with a symlinked or a copied install alike."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

PACKAGE = "robochlam_nodes"


def config_dir() -> Path:
    """The folder of default parameter files and DDS profiles.

    Looks beside the package source first (a ``--symlink-install`` or a source checkout), then in
    ``share/robochlam_nodes/config`` of every ament prefix.
    """
    candidates = [Path(str(resources.files(PACKAGE))).resolve().parent / "config"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / PACKAGE / "config")
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(
        "robochlam_nodes config folder not found in " + ", ".join(str(c) for c in candidates)
    )


def config_file(name: str) -> Path:
    """A file of the config folder, by name; FileNotFoundError says where it looked."""
    path = config_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f"config file {name!r} not found in {path.parent}")
    return path


def repo_root() -> Path | None:
    """The source checkout holding this package (None for an installed copy without one)."""
    root = Path(str(resources.files(PACKAGE))).resolve().parents[1]
    return root if (root / "robochlam_msgs").is_dir() else None
