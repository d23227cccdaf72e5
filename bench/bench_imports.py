"""What each deferred import (``# deferred:`` in dualdob/) would add to a process that does not need it.

Each row runs a fresh interpreter that first imports what the deferring module's process has
already loaded (the baseline), then times the deferred import alone; best of 3 processes (the
machine is shared, so the minimum is the figure that least depends on its load). The code
names the reason for deferring; this record holds the figure.
Run: .venv/bin/python bench/bench_imports.py
"""

from __future__ import annotations

import json
import subprocess
import sys

#: (row label, baseline imports, the deferred import, where it is deferred).
CASES = (
    ("python-control (with matplotlib)", "dualdob.app.api", "control",
     "dualdob/app/api.py (TuneResult.Cfa/Cfp, analyze), dualdob/tuning/optimize.py (continuous check)"),
    ("the rejection figure's module", "dualdob.cli.main, dualdob.cli.cmd_tune", "dualdob.app.figures",
     "dualdob/cli/cmd_tune.py (--plot)"),
    ("matplotlib, when a figure is drawn", "dualdob.cli.main, dualdob.cli.cmd_tune, dualdob.app.figures",
     "matplotlib.pyplot", "dualdob/plotting.py (new_figure)"),
    ("the excitation designer", "dualdob.cli.main, dualdob.app.api", "dualdob.excite.design",
     "dualdob/sim/experiments.py (stepped_sine, chirp, multisine)"),
    ("asyncio", "dualdob.cli.main, dualdob.fleet.runner", "asyncio",
     "dualdob/fleet/runner.py (the scheduler probe)"),
    ("numba", "numpy, scipy.signal", "numba", "dualdob/sim/compiled.py (the compiled kernel)"),
)

_PROBE = """
import importlib, json, sys, time
for name in sys.argv[1].split(","):
    importlib.import_module(name.strip())
t0 = time.perf_counter()
importlib.import_module(sys.argv[2])
print(json.dumps(time.perf_counter() - t0))
"""


def import_cost(baseline: str, target: str, repeats: int = 3) -> float:
    """Best-of-``repeats`` wall time [s] of ``import target`` in a fresh process that has imported ``baseline``."""
    return min(json.loads(subprocess.run([sys.executable, "-c", _PROBE, baseline, target], capture_output=True,
                                         text=True, check=True).stdout) for _ in range(repeats))


def main() -> None:
    print("deferred import: added wall time in a fresh process after its baseline (best of 3 processes)")
    rows = {}
    for label, baseline, target, where in CASES:
        s = import_cost(baseline, target)
        rows[label] = {"baseline": baseline, "import": target, "s": s, "deferred_in": where}
        print(f"  {label:36s} import {target:22s} {s * 1e3:7.1f} ms  after {baseline}; deferred in {where}")
    print(json.dumps({"deferred_imports": rows}))


if __name__ == "__main__":
    main()
