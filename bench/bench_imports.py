"""What each heavy optional import (``HEAVY_IMPORTS`` in scripts/structure.py) would add to a
process that does not need it, what the cheap ones imported at module level cost, and what each
command's start-up costs.

Each import row runs a fresh interpreter that first imports what the deferring module's process
has already loaded (the baseline), then times the deferred import alone. Each start-up row times
``dualdob ... --help`` in a fresh process: the top-level help loads no command module (the table
of ``dualdob.cli.commands``), a command's help loads that command's module and what it imports at
module level. Best of 3 processes (the machine is shared, so the minimum is the figure that least
depends on its load). The code names the reason for deferring; this record holds the figure.
Run: .venv/bin/python bench/bench_imports.py
"""

from __future__ import annotations

import json
import subprocess
import sys

#: (row label, baseline imports, the deferred import, where it is deferred).
CASES = (
    ("python-control (with matplotlib)", "dualdob.app.api", "control",
     "dualdob/app/api.py (analyze), dualdob/tuning/optimize.py (continuous check)"),
    ("matplotlib, when a figure is drawn", "dualdob.cli.main, dualdob.cli.cmd_tune",
     "matplotlib.pyplot", "dualdob/plotting.py (new_figure)"),
    ("dask.distributed (the fleet's cluster)", "dualdob.cli.main, dualdob.cli.cmd_fleet", "distributed",
     "dualdob/fleet/runner.py (fleet run)"),
    ("numba", "numpy, scipy.signal", "numba", "dualdob/sim/compiled.py (the compiled kernel)"),
    ("scipy.signal (with scipy.stats)", "numpy, scipy.optimize, scipy.fft", "scipy.signal",
     "dualdob/lti.py (balanced_ss), dualdob/excite/design.py (chirp)"),
    ("the experiment planner", "dualdob.cli.main, dualdob.cli.cmd_excite", "dualdob.app.plan",
     "dualdob/cli/cmd_excite.py (--plan, --shape-rule d-optimal)"),
)

#: (row label, baseline imports, the import): packages imported at module level because they are cheap
#: after the scipy every command loads.
CHEAP = tuple((label, "numpy, scipy.signal, scipy.optimize", target) for label, target in (
    ("HDF5 files", "h5py"), ("the cone programs", "cvxpy"), ("MATLAB files", "scipy.io"), ("UFF files", "pyuff"),
    ("the CMSIS-DSP kernels", "cmsisdsp")))

#: The command lines whose start-up is timed (the words after ``dualdob``).
STARTUPS = (("--help",), ("tune", "--help"), ("identify", "--help"), ("excite", "--help"), ("simulate", "--help"),
            ("fleet", "--help"), ("export", "--help"))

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


_START = """
import sys, time
t0 = time.perf_counter()
from dualdob.cli.main import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print(time.perf_counter() - t0, file=sys.stderr)
"""


def startup_cost(words: tuple[str, ...], repeats: int = 3) -> float:
    """Best-of-``repeats`` wall time [s] of ``dualdob WORDS`` in a fresh process (imports and run)."""
    return min(float(subprocess.run([sys.executable, "-c", _START, *words], capture_output=True, text=True,
                                    check=True).stderr.strip().splitlines()[-1]) for _ in range(repeats))


def main() -> None:
    print("deferred import: added wall time in a fresh process after its baseline (best of 3 processes)")
    rows = {}
    for label, baseline, target, where in CASES:
        s = import_cost(baseline, target)
        rows[label] = {"baseline": baseline, "import": target, "s": s, "deferred_in": where}
        print(f"  {label:36s} import {target:22s} {s * 1e3:7.1f} ms  after {baseline}; deferred in {where}")
    print("module-level import: added wall time in a fresh process after its baseline (best of 3 processes)")
    cheap = {}
    for label, baseline, target in CHEAP:
        cheap[label] = import_cost(baseline, target)
        print(f"  {label:36s} import {target:22s} {cheap[label] * 1e3:7.1f} ms  after {baseline}")
    print("start-up: wall time of the command in a fresh process, from its first import (best of 3 processes)")
    starts = {}
    for words in STARTUPS:
        line = "dualdob " + " ".join(words)
        starts[line] = startup_cost(words)
        print(f"  {line:36s} {starts[line] * 1e3:7.1f} ms")
    print(json.dumps({"deferred_imports": rows, "module_level": cheap, "startup": starts}))


if __name__ == "__main__":
    main()
