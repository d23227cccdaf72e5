"""``scripts/structure.py`` (the house's measures) loaded as a module for the tests that use it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_structure() -> ModuleType:
    """The script as a module (once per process: it caches parsed files)."""
    if "dualdob_structure" in sys.modules:
        return sys.modules["dualdob_structure"]
    spec = importlib.util.spec_from_file_location("dualdob_structure", ROOT / "scripts" / "structure.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod            # dataclasses resolve their module through sys.modules
    spec.loader.exec_module(mod)
    return mod
