"""`dualdob verify --paper --disturbance-psd FILE --runs 4`: wall of the command, with the base
motion evaluated by the inverse FFT (the default) and by the direct sum of its lines, in the
same run, and the largest relative difference of the figures the two print (``--json``).

Run: ``.venv/bin/python bench/bench_verify_psd.py`` (prints a table and one JSON line).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

from dualdob.psdfile import example_psd_path

#: The same command with the multisine's FFT evaluation switched off (the direct sum).
DIRECT = """
import sys
from dualdob.sim.disturbance import RandomPhaseMultisine
RandomPhaseMultisine._bins = lambda self, t: None
from dualdob.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def run(direct: bool) -> tuple[float, dict]:
    args = ["verify", "--paper", "--disturbance-psd", str(example_psd_path()), "--runs", "4", "--json", "--quiet"]
    cmd = [sys.executable, "-c", DIRECT, *args] if direct else [sys.executable, "-m", "dualdob", *args]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return time.perf_counter() - t0, json.loads(out)


def numbers(doc, path=""):
    """Every number of a JSON document, by its path."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from numbers(v, f"{path}/{k}")
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from numbers(v, f"{path}/{i}")
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        yield path, float(doc)


def main() -> None:
    fft_s, fft_doc = run(direct=False)
    direct_s, direct_doc = run(direct=True)
    a, b = dict(numbers(fft_doc)), dict(numbers(direct_doc))
    assert a.keys() == b.keys()
    rel = max((abs(a[k] - b[k]) / max(abs(b[k]), 1e-300) for k in a if b[k] != 0), default=0.0)
    print("verify --paper --disturbance-psd (bundled 1-20 Hz base rate) --runs 4, CLI wall [s]")
    print(f"  base motion by inverse FFT : {fft_s:6.1f}")
    print(f"  base motion by direct sum  : {direct_s:6.1f}")
    print(f"  largest relative difference of the {len(a)} printed figures: {rel:.1e} (target 1e-9)")
    print(json.dumps({"verify_psd_runs4_fft_s": fft_s, "verify_psd_runs4_direct_s": direct_s, "max_rel_diff": rel}))


if __name__ == "__main__":
    main()
