"""Simulator benchmark: speed of the Dual-DOB loop at 5 kHz against python-control, the
peak memory of a 60 s two-experiment sweep, and the two engines of the exact stability test
(interpreted vs compiled kernel, fresh processes: the crossover behind ``engine="auto"``).

Run: ``.venv/bin/python bench/bench_sim.py [--seconds 60] [--stability-only]`` (prints a table
and one JSON line).
"""

from __future__ import annotations

import argparse
import json
import platform as _pf
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np


def best_of(fn, n: int = 3) -> float:
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


# One fresh process per measurement: numpy/scipy imported first (as in `dualdob tune`), then
# the monodromy matrix of one platform with one engine: the first call, then the best of 3 warm calls.
# The crossover uses the slowest interpreted rate per step (conservative for "auto").
_ENGINE_PROBE = """
import json, sys, time
import numpy, scipy.optimize, scipy.signal
from dualdob.platform import Rates, load_platform
from dualdob.sim.loop import build_loop
from dualdob.sim.stability import active_states, monodromy_matrix
fast, ccd, engine = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
p = load_platform()
p = p.with_changes(rates=Rates(fast_hz=fast, ccd_hz=ccd, ccd_latency_frames=2))
setup = build_loop(p, p.design("paper"))
t0 = time.perf_counter(); monodromy_matrix(setup, engine=engine); t1 = time.perf_counter()
warm = []
for _ in range(3):
    t2 = time.perf_counter(); monodromy_matrix(setup, engine=engine); warm.append(time.perf_counter() - t2)
print(json.dumps({"work_steps": int(active_states(setup).size * setup.ratio), "first_s": t1 - t0,
                  "warm_s": min(warm), "numba_loaded": "numba" in sys.modules}))
"""


def engine_crossover(repeats: int = 3) -> dict:
    """Fresh-process cost of the monodromy matrix per engine (best of ``repeats`` processes)."""
    res = {}
    for fast, ccd in ((5000.0, 100.0), (4000.0, 200.0), (20000.0, 40.0)):
        for engine in ("interpreted", "compiled"):
            runs = [json.loads(subprocess.run([sys.executable, "-c", _ENGINE_PROBE, str(fast), str(ccd), engine],
                                              capture_output=True, text=True, check=True).stdout)
                    for _ in range(repeats)]
            best = min(runs, key=lambda r: r["first_s"])
            res[f"{fast:g} Hz / {ccd:g} Hz, {engine}"] = best
    per_step = max(v["warm_s"] / v["work_steps"] for k, v in res.items() if k.endswith("interpreted"))
    load = min(v["first_s"] - v["warm_s"] for k, v in res.items() if k.endswith("compiled"))
    return {"runs": res, "interpreted_s_per_step": per_step, "compiled_load_s": load,
            "crossover_steps": load / per_step}


def print_crossover(cr: dict) -> None:
    print("exact stability, monodromy matrix in a fresh process (best of 3 processes):")
    for k, v in cr["runs"].items():
        print(f"  {k:38s} work {v['work_steps']:6d} steps: first call {v['first_s']:.3f} s, "
              f"warm {v['warm_s']:.4f} s, numba loaded: {v['numba_loaded']}")
    print(f"  interpreted {cr['interpreted_s_per_step'] * 1e6:.1f} us/step; compiled kernel load "
          f"(import numba + cached code) {cr['compiled_load_s']:.3f} s -> crossover {cr['crossover_steps']:.0f} steps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per timing run")
    ap.add_argument("--control-seconds", type=float, default=5.0, help="simulated seconds for python-control")
    ap.add_argument("--stability-only", action="store_true", help="only the stability engines' crossover")
    args = ap.parse_args()

    cr = engine_crossover()
    if args.stability_only:
        print(f"machine: {_pf.machine()}, {__import__('os').cpu_count()} cores, Python {_pf.python_version()}")
        print_crossover(cr)
        print(json.dumps({"stability_engines": cr}))
        return

    import control

    from dualdob.loops.algebra import LoopBlocks
    from dualdob.loops.closedloop import closed_loop_ss
    from dualdob.platform import load_platform
    from dualdob.sim import SineDisturbance, simulate, sweep_experiments
    from dualdob.sweepfile import write_sweep

    p = load_platform()
    d = p.design("paper")
    fs = p.rates.fast_hz
    dist = SineDisturbance(1e-2, 3.0)
    t0 = time.perf_counter()
    simulate(p, d, structure="dual_dob", duration_s=0.1, disturbance=dist, noise=True, seed=0)
    first_call = time.perf_counter() - t0

    T = args.seconds
    res = {}
    for label, kw in (("dual_dob, noise on", dict(noise=True)), ("dual_dob, noise off", dict(noise=False)),
                      ("dual_dob, noise + saturation + quantisation", dict(noise=True, saturation=True, quantization=True))):
        el = best_of(lambda: simulate(p, d, structure="dual_dob", duration_s=T, disturbance=dist, seed=0, **kw))
        res[label] = T / el

    # python-control on the same closed loop: the continuous interconnection of the same blocks
    # (loops.closedloop, Pade(6) delays, the loop algebra's model of the sampled loop), driven
    # on the same 5 kHz time grid by forced_response; and its 5 kHz ZOH discretisation.
    sys_c = closed_loop_ss(LoopBlocks.from_platform(p, d))
    Tc = args.control_seconds
    t = np.arange(int(Tc * fs)) / fs
    thd, wd, ad = dist.signals(t)
    U = np.zeros((sys_c.ninputs, t.size))
    U[0], U[1], U[2] = thd, wd, ad
    el_c = best_of(lambda: control.forced_response(sys_c, T=t, U=U), n=1)
    sys_d = control.c2d(sys_c, 1 / fs)
    el_d = best_of(lambda: control.forced_response(sys_d, T=t, U=U), n=1)
    ours = res["dual_dob, noise on"]
    pc = {"forced_response, continuous closed loop": Tc / el_c, "forced_response, c2d(zoh) at 5 kHz": Tc / el_d}

    # peak memory of a 60 s two-experiment sweep (chirp 30 s + 30 s) written to HDF5
    mem = {}
    for label, kw in (("chirp 30 s + 30 s", dict(excitation="chirp", duration_s=30.0)),
                      ("stepped-sine default", dict(excitation="stepped-sine"))):
        tracemalloc.start()
        t0 = time.perf_counter()
        sw = sweep_experiments(p, seed=0, **kw)
        with tempfile.TemporaryDirectory() as tmp:
            write_sweep(Path(tmp) / "s.h5", sw)
        el = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        dur = sum(e.input.size / e.fs_hz for e in sw.experiments.values())
        mem[label] = {"simulated_s": dur, "wall_s": el, "peak_traced_MB": peak / 1e6}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3

    print(f"machine: {_pf.machine()}, {__import__('os').cpu_count()} cores, Python {_pf.python_version()}")
    print(f"first call (numba cache load or compile): {first_call:.2f} s")
    print(f"simulated seconds per wall second ({T:g} s runs, 5 kHz, best of 3):")
    for k, v in res.items():
        print(f"  {k:45s} {v:10.0f} s/s  ({v * fs / 1e6:.2f} M steps/s)")
    for k, v in pc.items():
        print(f"  python-control {k:30s} {v:10.1f} s/s   -> dualdob is {ours / v:.0f}x faster")
    for k, v in mem.items():
        print(f"sweep {k}: {v['simulated_s']:.1f} s simulated in {v['wall_s']:.2f} s, peak traced memory {v['peak_traced_MB']:.1f} MB")
    print(f"process max RSS: {rss:.0f} MB")
    print_crossover(cr)
    print(json.dumps({"stability_engines": cr, "sim_s_per_s": res, "python_control_s_per_s": pc, "ratio_vs_forced_response": ours / pc[
        "forced_response, continuous closed loop"], "sweep_memory": mem, "max_rss_MB": rss, "first_call_s": first_call}))


if __name__ == "__main__":
    main()
