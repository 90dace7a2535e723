"""Data shipped with celltool (installed as ``celltool_data``): the default module library."""

from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent
MODULES_DIR = DATA_DIR / "modules"
