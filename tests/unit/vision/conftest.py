"""Makes the ground-truth renderer (wire_scenes.py, beside this file) importable by the tests."""

import sys
from pathlib import Path

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:
    sys.path.insert(0, HERE)
