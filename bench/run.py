"""Run every benchmark in bench/ (``make bench``) and print the machine it ran on.

Each ``bench/bench_*.py`` is run in its own interpreter, one after the other, so that one
benchmark's memory and JIT caches do not colour another's figures. What each prints is also
written to ``bench/results/<script>.txt`` with the machine it ran on; ``make readme`` puts those
files into the README's benchmark section, so no figure there is typed by hand.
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


def relative_paths(text: str, root: Path) -> str:
    """The record without this checkout's absolute path (paths relative to the repository)."""
    return text.replace(str(root) + os.sep, "")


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
        proc = subprocess.Popen([sys.executable, str(script)], cwd=here.parent, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        lines = []
        assert proc.stdout is not None
        for line in proc.stdout:
            print(line, end="", flush=True)
            lines.append(line)
        rc = proc.wait()
        wall = time.perf_counter() - t0
        print(f"--- {script.name}: exit {rc}, {wall:.1f} s wall", flush=True)
        if rc == 0:
            results = here / "results"
            results.mkdir(exist_ok=True)
            tmp = results / f".{script.stem}.txt.tmp"
            tmp.write_text(f"machine: {machine()}; {time.strftime('%Y-%m-%d')}; {wall:.0f} s wall\n"
                           + relative_paths("".join(lines), here.parent))
            tmp.replace(results / f"{script.stem}.txt")
        status = status or rc
    return status


if __name__ == "__main__":
    sys.exit(main())
