"""Benchmark of ``dualdob demo`` on the bundled gimbal against the reference platform (target:
the gimbal's chain <= 2x the reference demo's wall, measured in one run).

Each demo (simulate sweep -> identify -> tune -> verify -> export -> figures -> report) runs in
a fresh interpreter, the two platforms alternated, 2 runs each; printed: wall and CPU time of
the command (min-max; the machine is shared, so the CPU time is the figure that does not depend
on its load) and the ratio of the minima, and the demo's own wall per stage of the last run.
Run: .venv/bin/python bench/bench_demo_platforms.py
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dualdob.platform import reference_platform_path

CASES = {"reference (5 kHz / 100 Hz)": [], "gimbal (2 kHz / 50 Hz)":
         ["--platform", str(reference_platform_path().with_name("gimbal_platform.toml"))]}
RUNS = 2


def main() -> None:
    print(f"load average at the start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (the machine is shared)")
    walls: dict[str, list[float]] = {k: [] for k in CASES}
    cpus: dict[str, list[float]] = {k: [] for k in CASES}
    stages: dict[str, list[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(RUNS):
            for name, args in CASES.items():
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                p = subprocess.run([sys.executable, "-m", "dualdob", "demo", *args, "-o", str(Path(tmp) / "out")],
                                   check=True, capture_output=True, text=True)
                walls[name].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpus[name].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
                stages[name] = re.findall(r"done in ([0-9.]+ s)", p.stderr)
    for name in CASES:
        print(f"{name}: dualdob demo wall {min(walls[name]):.2f}-{max(walls[name]):.2f} s, CPU "
              f"{min(cpus[name]):.2f}-{max(cpus[name]):.2f} s ({RUNS} runs, fresh interpreters); stages "
              + ", ".join(stages[name]))
    ref, gim = CASES
    print(f"gimbal / reference: wall {min(walls[gim]) / min(walls[ref]):.2f}x, CPU "
          f"{min(cpus[gim]) / min(cpus[ref]):.2f}x (target <= 2x)")


if __name__ == "__main__":
    main()
