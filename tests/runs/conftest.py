"""Capture-run tests: their helper modules (fake_ur, ur_harness, fake_grbl,
capture_zygote, runs_helpers) are imported by name, so this folder goes on ``sys.path``."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))
