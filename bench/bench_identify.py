"""Benchmark of ``dualdob identify`` (not a test): speed, a generic-start comparison, and a
time-domain Monte Carlo of the Ga fit against its Cramér–Rao bound.

Run: ``.venv/bin/python bench/bench_identify.py [--seeds 60]``

1. Speed: a ~60 s, 5 kHz stepped-sine sweep of each experiment (acceleration and velocity,
   ~290 000 samples each) written with ``write_sweep``; wall time of ``read_sweep`` + ``identify``
   after import (first call and best of 5). Target <= 1 s.
2. Beside it: ``scipy.optimize.least_squares`` on the raw complex residual ``[Re, Im](G(p) - H)``
   (unweighted) from a generic start ``Ka=1, wn=10 rad/s, xi=0.5, Ta=1e-3 s``: iterations, time,
   final cost, and where it ends, against our SK start + weighted fit.
3. Time-domain Monte Carlo: stepped-sine time series (steady-state sinusoids through Eq. 34 plus
   white output noise), ``estimate_frf`` + ``fit_ga`` per seed; coverage of the 95 % intervals and
   the sample standard deviation over sqrt(CRB) of the true per-line variance ``4 s^2/(N |U|^2)``.
4. The same Monte Carlo through every reader (``--reader-seeds``): each seed's record written as
   a sweep file, a stepped-sine CSV with its step table, a MAT v5 file, UFF 58 binary time
   records, a UFF 58 ASCII FRF record with its coherence record (``--averages 16``) and a MAT
   v7.3 FRF with its variance, each read back by :func:`dualdob.sysid.sources.read_input`
   and identified: coverage and sd/sqrt(CRB) per reader.
"""

from __future__ import annotations

import argparse
import os
import platform as _pf
import tempfile
import time

import numpy as np
import scipy.optimize

from dualdob.lti import Rational
from dualdob.platform import load_platform
from dualdob.sweepfile import read_sweep, write_sweep
from dualdob.sysid import crb_ga, estimate_frf, fit_ga, identify
from dualdob.sysid.forms import ga_from_rational, ga_response, ga_response_zoh
from dualdob.sysid.synthetic import stepped_sine, synthetic_sweep

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
NAMES = ("Ka", "wn", "xi", "Ta")


def make_sweep(path: str) -> float:
    P = load_platform()
    # the velocity object is 6th order: its high-SNR lines need the resonant Gp form (lag2 is refused, chi2/dof > 100)
    # 30 + 30 steps: 0.7 s settling + max(4 periods, 0.8 s) analysis, whole periods: ~60 s each
    sw = synthetic_sweep(P.Ga, P.Ca, P.Cv, ga_freqs_hz=np.geomspace(1, 200, 30), gv_freqs_hz=np.geomspace(1, 100, 30),
                         settle_s=0.7, min_periods=4, min_window_s=0.8, seed=1)
    write_sweep(path, sw)
    return sw.experiments["acceleration"].input.size / 5000.0


def bench_speed(path: str) -> dict:
    P = load_platform()
    t0 = time.perf_counter()
    r = identify(read_sweep(path), platform=P, gp_form="auto")
    first = time.perf_counter() - t0
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        r = identify(read_sweep(path), platform=P, gp_form="auto")
        times.append(time.perf_counter() - t0)
    return {"first_s": first, "best_s": min(times), "median_s": float(np.median(times)), "result": r}


def bench_generic(r) -> None:
    frf = r.frf["acceleration"]
    f, H = frf.freq_hz, frf.H
    w = 2 * np.pi * f
    truth = ga_from_rational(EQ34)

    def raw(p):
        d = ga_response(p, w) - H
        return np.concatenate([d.real, d.imag])

    p0 = np.array([1.0, 10.0, 0.5, 1e-3])
    t0 = time.perf_counter()
    res = scipy.optimize.least_squares(raw, p0, method="lm", max_nfev=20000)
    tg = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = fit_ga(frf, sampling_hz=5000.0)
    to = time.perf_counter() - t0
    ours = np.array([m.params[k].value for k in NAMES])
    print("\n2. generic start vs ours (acceleration FRF of the speed sweep, 30 lines)")
    print(f"   scipy least_squares raw complex residual, start {p0.tolist()}: nfev {res.nfev}, "
          f"{tg * 1e3:.1f} ms, final cost {res.cost:.4g}, status {res.status}")
    print(f"      ends at {dict(zip(NAMES, np.round(res.x, 6)))}; rel. error vs truth "
          f"{np.round(res.x / truth - 1, 4).tolist()}")
    print(f"   ours (SK start + weighted LS, ZOH model): nfev {m.quality['nfev']}, {to * 1e3:.1f} ms, "
          f"raw cost of its own (ZOH) model {0.5 * np.sum(np.abs(ga_response_zoh(ours, w, 5000.0) - H) ** 2):.4g}, "
          f"chi2/dof {m.quality['chi2_per_dof']:.3g}")
    print(f"      rel. error vs truth {np.round(ours / truth - 1, 5).tolist()}")


def bench_mc(seeds: int) -> None:
    f = np.geomspace(1, 300, 30)
    sd = 0.05
    truth = ga_from_rational(EQ34)
    est, cov = [], []
    t0 = time.perf_counter()
    n = None
    for seed in range(seeds):
        e = stepped_sine(EQ34, "acceleration", f, fs_hz=5000.0, method="steady", settle_s=0.0, min_window_s=0.2,
                         min_periods=16, noise_sd=sd, seed=seed)
        n = (e.step_stop - e.step_start).astype(float)
        m = fit_ga(estimate_frf(e))
        est.append([m.params[k].value for k in NAMES])
        cov.append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1] for k, t in zip(NAMES, truth)])
    dt = time.perf_counter() - t0
    var = 4 * sd**2 / n                                  # |U| = 1
    crb = np.sqrt(np.diag(crb_ga(truth, f, var)))
    est, cov = np.array(est), np.array(cov)
    print(f"\n3. time-domain Monte Carlo: {seeds} seeds, 30 stepped-sine lines 1-300 Hz, output noise sd {sd}, "
          f"{dt:.1f} s")
    print(f"   {'param':5s} {'coverage':>9s} {'sd/sqrt(CRB)':>13s} {'bias/sd':>8s}")
    for i, k in enumerate(NAMES):
        s = est[:, i].std(ddof=1)
        print(f"   {k:5s} {cov[:, i].mean():9.2f} {s / crb[i]:13.3f} {(est[:, i].mean() - truth[i]) / s:8.3f}")


def _write_all(d: str, e, E) -> dict:
    """The record ``e`` (and its FRF estimate ``E``) in every format; the read options of each."""
    import scipy.io

    from dualdob.sweepfile import SweepFile
    from dualdob.sysid.matfile import write_mat73
    from dualdob.sysid.sources import InputOptions
    from dualdob.sysid.uff import write_uff_frf, write_uff_time

    j = lambda n: os.path.join(d, n)  # noqa: E731
    steps = np.column_stack([e.step_freq, e.step_start, e.step_stop])
    write_sweep(j("s.h5"), SweepFile({"acceleration": e}))
    np.savetxt(j("s.csv"), np.column_stack([e.input, e.output]), delimiter=",", fmt="%.17g")
    np.savetxt(j("steps.csv"), steps, delimiter=",", fmt="%.17g")
    scipy.io.savemat(j("s5.mat"), {"u": e.input[:, None], "y": e.output[:, None], "fs": e.fs_hz, "steps": steps})
    write_uff_time(j("t.uff"), e.fs_hz, e.input, e.output, binary=True)
    coh = np.abs(E.H) ** 2 / (np.abs(E.H) ** 2 + 16 * E.variance)
    write_uff_frf(j("f.uff"), E.freq_hz, E.H, coherence=coh)
    write_mat73(j("f73.mat"), {"f": E.freq_hz, "H": E.H, "Hvar": E.variance})
    st = dict(excitation="stepped-sine", steps=j("steps.csv"))
    return {"sweep file": (j("s.h5"), InputOptions()),
            "CSV + step table": (j("s.csv"), InputOptions(fs_hz=e.fs_hz, **st)),
            "MAT v5": (j("s5.mat"), InputOptions(excitation="stepped-sine")),
            "UFF 58 time (binary)": (j("t.uff"), InputOptions(**st)),
            "UFF 58 FRF + coherence": (j("f.uff"), InputOptions(averages=16)),
            "MAT v7.3 FRF + variance": (j("f73.mat"), InputOptions())}


def bench_readers(seeds: int) -> None:
    from dualdob.sysid.sources import read_input

    f = np.geomspace(1, 300, 30)
    sd = 0.05
    truth = ga_from_rational(EQ34)
    est: dict[str, list] = {}
    cov: dict[str, list] = {}
    t0 = time.perf_counter()
    n = None
    with tempfile.TemporaryDirectory() as d:
        for seed in range(seeds):
            e = stepped_sine(EQ34, "acceleration", f, fs_hz=5000.0, method="steady", settle_s=0.0, min_window_s=0.2,
                             min_periods=16, noise_sd=sd, seed=seed)
            n = (e.step_stop - e.step_start).astype(float)
            for name, (path, opt) in _write_all(d, e, estimate_frf(e)).items():
                m = identify(read_input(path, opt).sweep, sampling="none").model.Ga
                est.setdefault(name, []).append([m.params[k].value for k in NAMES])
                cov.setdefault(name, []).append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1]
                                                 for k, t in zip(NAMES, truth)])
    dt = time.perf_counter() - t0
    crb = np.sqrt(np.diag(crb_ga(truth, f, 4 * sd**2 / n)))
    print(f"\n4. the same Monte Carlo through every reader: {seeds} seeds, {dt:.1f} s")
    print(f"   {'reader':26s} " + " ".join(f"{k + ' cov':>8s} {k + ' sd/CRB':>10s}" for k in NAMES))
    for name in est:
        E_, C_ = np.array(est[name]), np.array(cov[name])
        cells = " ".join(f"{C_[:, i].mean():8.2f} {E_[:, i].std(ddof=1) / crb[i]:10.3f}" for i in range(4))
        print(f"   {name:26s} {cells}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--reader-seeds", type=int, default=12)
    a = ap.parse_args()
    print(f"machine: {_pf.machine()}, {os.cpu_count()} cores, Python {_pf.python_version()}")
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "sweep.h5")
        dur = make_sweep(path)
        print(f"\n1. identify on a {dur:.1f} s per experiment, 5 kHz, two-experiment sweep file "
              f"({os.path.getsize(path) / 1e6:.1f} MB)")
        s = bench_speed(path)
        print(f"   read_sweep + identify wall: first {s['first_s']:.3f} s, best {s['best_s']:.3f} s, "
              f"median {s['median_s']:.3f} s (target <= 1 s)")
        r = s["result"]
        print(f"   Ga: {', '.join(f'{k}={p.value:.6g}' for k, p in r.model.Ga.params.items())}")
        bench_generic(r)
    bench_mc(a.seeds)
    bench_readers(a.reader_seeds)


if __name__ == "__main__":
    main()
