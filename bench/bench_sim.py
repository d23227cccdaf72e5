"""Simulator benchmark: speed of the Dual-DOB loop at 5 kHz against python-control, and the
peak memory of a 60 s two-experiment sweep.

Run: ``.venv/bin/python bench/bench_sim.py [--seconds 60]`` (prints a table and one JSON line).
"""

from __future__ import annotations

import argparse
import json
import platform as _pf
import resource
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per timing run")
    ap.add_argument("--control-seconds", type=float, default=5.0, help="simulated seconds for python-control")
    args = ap.parse_args()

    import control

    from dualdob.platform import load_platform
    from dualdob.sim import SineDisturbance, simulate, sweep_experiments
    from dualdob.sweepfile import write_sweep
    from dualdob.tuning.closedloop import closed_loop_ss
    from dualdob.tuning.loops import LoopBlocks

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
    # (tuning.closedloop, Pade(6) delays, the loop algebra's model of the sampled loop), driven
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
    print(json.dumps({"sim_s_per_s": res, "python_control_s_per_s": pc, "ratio_vs_forced_response": ours / pc[
        "forced_response, continuous closed loop"], "sweep_memory": mem, "max_rss_MB": rss, "first_call_s": first_call}))


if __name__ == "__main__":
    main()
