"""Benchmark of ``dualdob excite`` (not a test): crest factors, speed, and a Monte Carlo of the
optimised multisine against the default stepped sine and against the plan's prediction.

Run: ``.venv/bin/python bench/bench_excite.py [--seeds 400]``

1. Crest factors of the issue's two cases (5 kHz): 200 lines every 5 Hz from 5 to 1000 Hz (0.2 s
   period) and 200 log-spaced lines over 1-1000 Hz (10 s period, 188 distinct bins): random phases
   (median of 50 seeds), Schroeder phases, and the optimised phases (clipping and projection, then
   the L_p stages) at the default effort (25 L-BFGS iterations per stage) and at 100, with the
   wall time of each optimisation. Targets <= 1.40 and <= 2.3.
2. Speed: ``dualdob excite`` in-process (after import) for 2^16 samples per period (1-1000 Hz,
   log:200, 4 periods, the sweep-file skeleton only; and all four files), best of 3. Target <= 1 s.
3. Monte Carlo, same measuring time and peak amplitude (1 V), white accelerometer noise of the
   reference platform (2e-3 rad/s^2/sqrt(Hz)): the default stepped sine of ``simulate sweep``
   (30 steps 1-1000 Hz, 0.5 s settling) against two multisines, each crest-optimised and played for
   as many periods as fit, the first dropped as the transient: flat (1-1000 Hz, log:200, 2 s period)
   and D-optimal for the prior model (``--shape-rule d-optimal``: the power on the few 1 Hz-grid
   lines that maximise the Fisher information, :func:`dualdob.app.plan.d_optimal_weights`, and 10 %
   on 8 log-spaced check lines). Each seed: the
   ZOH-sampled response of Eq. 34 (:func:`dualdob.sysid.synthetic.zoh_filter`) plus noise,
   ``estimate_frf`` + ``fit_ga`` through the hold. Sample standard deviation of each parameter
   against the plan's prediction (``excite --plan``: Cramer-Rao bound from the per-line variance
   ``2 S fs / (N A^2)``); the issue asks agreement within 10 %. The sample sd of ``M`` seeds has a
   relative standard error of ``1/sqrt(2 (M - 1))`` (3.5 % at 400).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import tempfile
import time
from dataclasses import replace

import numpy as np

from dualdob.app.plan import d_optimal_weights, plan_experiment
from dualdob.excite import crest
from dualdob.excite.design import design_multisine, stepped_sine
from dualdob.excite.lines import line_grid
from dualdob.lti import Rational
from dualdob.modelfile import FittedModel, ModelFile, Param
from dualdob.sweepfile import Experiment
from dualdob.sysid import estimate_frf, fit_ga
from dualdob.sysid.forms import GA_PARAMS, GA_UNITS, ga_from_rational
from dualdob.sysid.synthetic import zoh_filter

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
FS = 5000.0


def bench_crest() -> None:
    print("1. crest factor (max|x|/rms) of one period")
    for label, band, period, lines, target in (("200 lines every 5 Hz, 5-1000 Hz, 0.2 s", (5.0, 1000.0), 0.2, "lin", 1.40),
                                               ("200 log lines 1-1000 Hz, 10 s", (1.0, 1000.0), 10.0, "log:200", 2.3)):
        g = line_grid(band, FS, period_s=period, lines=lines)
        N, k, A = g.period_samples, g.bins, np.ones(g.bins.size)
        rnd = [crest.crest_factor(crest.synthesize(N, k, A, crest.random_phases(k.size, np.random.default_rng(s))))
               for s in range(50)]
        sch = crest.crest_factor(crest.synthesize(N, k, A, crest.schroeder_phases(A)))
        print(f"   {label} ({k.size} distinct bins, {N} samples): random median {np.median(rnd):.3f} "
              f"(min {min(rnd):.3f}, max {max(rnd):.3f}), Schroeder {sch:.3f}")
        for it in (25, 100):
            for start, ph in (("Schroeder", crest.schroeder_phases(A)),
                              ("random seed 0", crest.random_phases(k.size, np.random.default_rng(0)))):
                t0 = time.perf_counter()
                r = crest.minimise_crest(N, k, A, ph, iterations=it)
                dt = time.perf_counter() - t0
                print(f"      optimised from {start:13s}, {it:3d} iterations/stage: {r.crest:.3f} "
                      f"(after clipping {r.crest_clip:.3f}; {r.evaluations} evaluations, {dt:.2f} s) "
                      f"-> {'meets' if r.crest <= target else 'MISSES'} <= {target}")


def bench_speed() -> None:
    from dualdob.cli.main import main

    period = 2 ** 16 / FS
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\n2. dualdob excite, 2^16 = 65536 samples per period ({period:g} s at 5 kHz), 1-1000 Hz log:200, "
          f"4 periods, in-process after import (load average {load} on {os.cpu_count()} cores: wall times scale with it)")
    with tempfile.TemporaryDirectory() as d:
        for fmts in ("h5", "csv,mat,h,h5"):
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                try:
                    with contextlib.redirect_stdout(io.StringIO()):
                        main(["excite", "--band", "1-1000Hz", "--period", f"{period!r}s", "--formats", fmts,
                              "-o", os.path.join(d, "e")])
                except SystemExit as exc:
                    assert exc.code in (0, None), exc.code
                times.append(time.perf_counter() - t0)
            print(f"   --formats {fmts}: best {min(times):.3f} s, median {np.median(times):.3f} s (target <= 1 s)")
        g = line_grid((1.0, 1000.0), FS, period_s=period, lines="log:200")
        t0 = time.perf_counter()
        e = design_multisine(g, 1.0)
        print(f"   design alone: {time.perf_counter() - t0:.3f} s, crest factor {e.crest:.3f}, {g.bins.size} lines")


def _prior() -> ModelFile:
    p = ga_from_rational(EQ34)
    params = {n: Param(float(v), GA_UNITS[n], (0.9 * v, 1.1 * v)) for n, v in zip(GA_PARAMS, p)}
    return ModelFile(Ga=FittedModel("Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))", params, EQ34,
                                    quality={"fit_band_hz": [1.0, 1000.0]}), Gp=None)


def bench_mc(seeds: int) -> None:
    density = 2e-3
    sd = density * math.sqrt(FS / 2)               # per sample: sigma^2 = S fs / 2
    S = density ** 2

    def psd(f: np.ndarray) -> np.ndarray:
        return np.full(np.shape(f), S)

    ss = stepped_sine(1.0, 1000.0, 30, 1.0, FS, settle_s=0.5)
    T = ss.duration_s
    g = line_grid((1.0, 1000.0), FS, period_s=2.0, lines="log:200")
    P = int(T // g.period_s) - 1                   # one more period is the transient
    ms = design_multisine(g, 1.0, periods=P)
    g1 = line_grid((1.0, 1000.0), FS, period_s=1.0, lines="log:200")
    w = d_optimal_weights(_prior(), g1.freq_hz, check_lines=8)     # as excite --shape-rule d-optimal
    gd = replace(g1, bins=g1.bins[w > 0])
    dopt = design_multisine(gd, 1.0, periods=int(T // 1.0) - 1, relative_amplitudes=np.sqrt(w[w > 0] / w.max()))
    truth = ga_from_rational(EQ34)
    print(f"\n3. Monte Carlo, {seeds} seeds: same time ({T:.1f} s) and peak (1 V); noise {density:g} rad/s^2/sqrt(Hz) "
          f"(sd {sd:.3g} per sample)")
    print(f"   stepped sine: 30 steps 1-1000 Hz, {T:.1f} s; multisine (flat): {g.bins.size} lines 1-1000 Hz (log:200 on a "
          f"0.5 Hz grid), crest {ms.crest:.3f}, {P} + 1 periods of 2 s; multisine (d-optimal, excite --shape "
          f"model.json --shape-rule d-optimal --df 1Hz): {gd.bins.size} lines at "
          f"{', '.join(f'{x:g}' for x in gd.freq_hz)} Hz, crest {dopt.crest:.3f}, {dopt.periods} + 1 periods of 1 s")
    rows = {}
    for name, e in (("stepped sine", ss), ("multisine (flat)", ms), ("multisine (d-optimal)", dopt)):
        P = e.periods
        g = e.grid
        plan = plan_experiment(e, _prior(), psd, "white")
        x = e.signal if e.grid is None else np.tile(e.x, P + 1)
        y0 = zoh_filter(EQ34, FS, x)
        est = []
        t0 = time.perf_counter()
        for seed in range(seeds):
            y = y0 + sd * np.random.default_rng(seed).normal(size=y0.size)
            if e.grid is None:
                ex = Experiment("acceleration", FS, "stepped-sine", x, y, step_freq=e.steps.freq_hz,
                                step_start=e.steps.start, step_stop=e.steps.stop)
            else:
                n0 = g.period_samples                 # drop the transient period
                ex = Experiment("acceleration", FS, "multisine", x[n0:], y[n0:], period_samples=g.period_samples,
                                excited_bins=g.bins)
            m = fit_ga(estimate_frf(ex), sampling_hz=FS)
            est.append([m.params[k].value for k in GA_PARAMS])
        dt = time.perf_counter() - t0
        est = np.array(est)
        mc = est.std(axis=0, ddof=1)
        pred = np.array([plan.params[k].sd for k in GA_PARAMS])
        rows[name] = (mc, pred)
        print(f"   {name} ({dt:.1f} s): param  MC sd  (rel)  predicted sd  MC/predicted  bias/sd")
        for i, k in enumerate(GA_PARAMS):
            print(f"      {k:3s} {mc[i]:11.4g} ({100 * mc[i] / truth[i]:.3g} %) {pred[i]:11.4g} {mc[i] / pred[i]:8.3f} "
                  f"{(est[:, i].mean() - truth[i]) / mc[i]:8.2f}")
    a = rows["stepped sine"][0]
    for name in ("multisine (flat)", "multisine (d-optimal)"):
        b = rows[name][0]
        print(f"   {name} sd / stepped-sine sd (MC): " + ", ".join(f"{k} {b[i] / a[i]:.3f}" for i, k in enumerate(GA_PARAMS)))
    worst = max(abs(mc / pr - 1).max() for mc, pr in rows.values())
    print(f"   largest |MC/predicted - 1|: {100 * worst:.1f} % (standard error of the MC sd "
          f"{100 / math.sqrt(2 * (seeds - 1)):.1f} %; the issue asks <= 10 %)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=400)
    a = ap.parse_args()
    bench_crest()
    bench_speed()
    bench_mc(a.seeds)


if __name__ == "__main__":
    main()
