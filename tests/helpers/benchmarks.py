"""The scripts under ``benchmarks/`` as modules: they ``import report`` from their own folder, so it goes on ``sys.path``."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
SCRIPTS = tuple(sorted(p.stem for p in BENCHMARKS.glob("*.py")))


def load(name: str) -> ModuleType:
    """``benchmarks/<name>.py`` imported (not run: every script's work is under ``main``)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    return importlib.import_module(name)
