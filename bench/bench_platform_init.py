"""Benchmark of ``dualdob platform init --design-loops`` (target: <= 5 s wall per command).

Two plants: the reference platform's Ga (5 kHz / 100 Hz) and the bundled gimbal's two-mass Ga
(2 kHz / 50 Hz). For each, the command's wall and CPU time in a fresh interpreter (interpreter
start, imports, design, multi-rate check, writing the file; min and max of 3 runs: the machine
is shared, so the CPU time is the figure that does not depend on its load), and the CPU time of
:func:`dualdob.loops.loopdesign.design_loops` alone in this process (min of 3). Also the
achieved disk margins, so that a faster search that designs worse shows here.
Run: .venv/bin/python bench/bench_platform_init.py
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dualdob.loops.loopdesign import design_loops
from dualdob.platform import load_platform, reference_platform_path

CASES = {
    "reference (5 kHz / 100 Hz)": (reference_platform_path(), ["--fast-hz", "5kHz", "--ccd-hz", "100",
                                                                "--ccd-latency-frames", "2"]),
    "gimbal two-mass (2 kHz / 50 Hz)": (reference_platform_path().with_name("gimbal_platform.toml"),
                                        ["--fast-hz", "2kHz", "--ccd-hz", "50", "--ccd-latency-frames", "1"]),
}


def _expr(g) -> str:  # noqa: ANN001
    return "[" + ", ".join(repr(float(x)) for x in g.num) + "] / [" + ", ".join(repr(float(x)) for x in g.den) + "]"


def main() -> None:
    import os

    print(f"load average at the start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (the machine is shared)")
    with tempfile.TemporaryDirectory() as tmp:
        for name, (path, rates) in CASES.items():
            p = load_platform(path)
            walls, child_cpu = [], []
            for _ in range(3):
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "dualdob", "platform", "init", "--ga", _expr(p.Ga_model), *rates,
                                "--design-loops", "-o", str(Path(tmp) / "p.toml")], check=True, capture_output=True)
                walls.append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                child_cpu.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
            cpus = []
            for _ in range(3):
                t0 = time.process_time()
                d = design_loops(p)
                cpus.append(time.process_time() - t0)
            m = d.summary.margins
            worst = min(m.points.values(), key=lambda x: x.alpha)
            print(f"{name}: platform init --design-loops wall {min(walls):.2f}-{max(walls):.2f} s, CPU "
                  f"{min(child_cpu):.2f}-{max(child_cpu):.2f} s (3 runs, fresh interpreters; target 5 s wall); "
                  f"design_loops CPU {min(cpus):.2f} s; worst disk margin {worst.gain_margin_db:.2f} dB / "
                  f"{worst.phase_margin_deg:.1f} deg at {worst.point}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
