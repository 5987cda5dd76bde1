"""The project's one JSON writer: numpy values converted, NaN refused, files replaced atomically."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def json_default(value: Any) -> Any:
    """``json.dump``'s ``default``: numpy scalars and arrays as Python numbers and lists.

    Raises:
        TypeError: For any other type.
    """
    if isinstance(value, np.floating | np.integer | np.bool_):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


def dumps(data: Any, indent: int = 2) -> str:
    """JSON text of ``data`` (NaN and infinity refused: ValueError)."""
    return json.dumps(data, indent=indent, default=json_default, allow_nan=False)


def write_json(path: str | Path, data: Any, indent: int = 2) -> Path:
    """Write ``data`` as JSON to ``path`` atomically (a temporary file renamed into place).

    Returns:
        The path written.

    Raises:
        ValueError: If the data holds NaN or infinity (the file is then left as it was).
        OSError: If the folder cannot be written.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(dumps(data, indent))
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
