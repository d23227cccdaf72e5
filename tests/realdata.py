"""Where the shared third-party data sets are: ``$DUALDOB_REAL_DATA``, or a ``shared/data/real``
folder beside one of this checkout's parent folders (no machine path is written in the repository)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["real_data_dir"]


def real_data_dir() -> Path:
    """The data folder (it may not exist: tests then skip with the path they looked for)."""
    env = os.environ.get("DUALDOB_REAL_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "shared" / "data" / "real"
        if cand.is_dir():
            return cand
    return here.parents[1] / "shared" / "data" / "real"
