"""Run every benchmark in bench/ (``make bench``) and print the machine it ran on.

Each ``bench/bench_*.py`` is run in its own interpreter, one after the other, so that one
benchmark's memory and JIT caches do not colour another's figures.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from pathlib import Path


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores ({cpu}), "
            f"Python {platform.python_version()}")


def main() -> int:
    here = Path(__file__).resolve().parent
    only = set(sys.argv[1:])
    print(f"machine: {machine()}")
    status = 0
    for script in sorted(here.glob("bench_*.py")):
        if only and script.stem not in only and script.stem.removeprefix("bench_") not in only:
            continue
        print(f"\n=== {script.name} ===", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, str(script)], cwd=here.parent)
        print(f"--- {script.name}: exit {rc}, {time.perf_counter() - t0:.1f} s wall", flush=True)
        status = status or rc
    return status


if __name__ == "__main__":
    sys.exit(main())
