"""Benchmark of ``dualdob excite`` (not a test): crest factors, speed, and a Monte Carlo of the
optimised multisine against the default stepped sine and against the plan's prediction.

Run: ``.venv/bin/python bench/bench_excite.py [--seeds 400]``

1. Crest factors of the issue's two cases (5 kHz): 200 lines every 5 Hz from 5 to 1000 Hz (0.2 s
   period) and 200 log-spaced lines over 1-1000 Hz (10 s period, 188 distinct bins): random phases
   (median of 50 seeds), Schroeder phases, and the optimised phases (clipping and projection, then
   the L_p stages) at the default (p = 4 ... 1024, 40 L-BFGS iterations per stage), at the previous
   default (p = 4 ... 256, 25 iterations) and at 100 iterations, with the wall time of each
   optimisation. Targets <= 1.40 and <= 2.3.
2. Speed: ``dualdob excite`` for 2^16 samples per period (1-1000 Hz, log:200, 4 periods): end to
   end as a command (a fresh process, imports included: what the user waits for) with all four
   files, and in-process after import (the skeleton only; all four files), best of 3, and each
   writer alone. Target <= 1 s.
3. Monte Carlo, same measuring time and peak amplitude (1 V), white accelerometer noise of the
   reference platform (2e-3 rad/s^2/sqrt(Hz)): the default stepped sine of ``simulate sweep``
   (30 steps 1-1000 Hz, 0.5 s settling) against three multisines, each crest-optimised and played for
   as many periods as fit, the first dropped as the transient: flat with ``excite``'s default lines
   and period for 1-1000 Hz (``DEFAULT_LINES`` on a 1 s period), flat with 200 log lines (1-1000 Hz,
   log:200, 2 s period) and D-optimal for the prior model (``--shape-rule d-optimal``: the power on the few 1 Hz-grid
   lines that maximise the Fisher information, :func:`dualdob.app.plan.d_optimal_weights`, and 10 %
   on 8 log-spaced check lines). Each seed: the
   ZOH-sampled response of Eq. 34 (:func:`dualdob.sysid.synthetic.zoh_filter`) plus noise,
   ``estimate_frf`` + ``fit_ga`` through the hold. Sample standard deviation of each parameter
   against the plan's prediction (``excite --plan``: the expected sd of the fit whose line weights
   are variances estimated on ``2 (K - 1)`` degrees of freedom, beside the Cramer-Rao bound, from
   the per-line variance ``2 S fs / (N A^2)``); the issue asks agreement within 10 %. The sample sd
   of ``M`` seeds has a relative standard error of ``1/sqrt(2 (M - 1))`` (3.5 % at 400).
4. The velocity experiment's plan (``Gp~`` of the lag form, the reference platform's
   ``1/(s (1.8e-6 s^2 + 3.6e-3 s + 1))``): a multisine of 40 log lines over 1-300 Hz, 1 s period,
   4 and 16 periods, steady-state response of ``w/v = s Gp~`` plus white gyro-like noise
   (2e-3 rad/s/sqrt(Hz)), ``estimate_frf`` + ``fit_gp_form(lag2)`` per seed, against the plan.

Run ``--sections 1,2`` for the quick parts; the record (``bench/results/bench_excite.txt``) is
the output of a full run, or of one with some sections re-run and spliced in (``--splice
bench/results/bench_excite.txt``, which says so at its end).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import platform as _pf
import re
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dualdob.app.plan import d_optimal_weights, plan_experiment
from dualdob.errors import DualdobWarning
from dualdob.excite import crest, writers
from dualdob.excite.design import design_multisine, stepped_sine
from dualdob.excite.lines import DEFAULT_LINES, line_grid
from dualdob.lti import Rational
from dualdob.modelfile import FittedModel, ModelFile, Param
from dualdob.sweepfile import Experiment
from dualdob.sysid import estimate_frf, fit_ga
from dualdob.sysid.forms import GA_PARAMS, GA_UNITS, ga_from_rational, gp_rational, gp_response
from dualdob.sysid.gpform import fit_gp_form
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
        for label2, kw in (("default", {}), ("previous default", dict(iterations=25, schedule=(4, 16, 64, 256))),
                           ("100 iterations/stage", dict(iterations=100))):
            for start, ph in (("Schroeder", crest.schroeder_phases(A)),
                              ("random seed 0", crest.random_phases(k.size, np.random.default_rng(0)))):
                t0 = time.perf_counter()
                r = crest.minimise_crest(N, k, A, ph, **kw)
                dt = time.perf_counter() - t0
                print(f"      optimised from {start:13s}, {label2:20s}: {r.crest:.3f} "
                      f"(after clipping {r.crest_clip:.3f}; {r.evaluations} evaluations, {dt:.2f} s) "
                      f"-> {'meets' if r.crest <= target else 'MISSES'} <= {target}")


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def _child_cpu() -> float:
    """User + system CPU [s] of the finished child processes so far (the wall time of a run on a
    busy machine includes the waits for a core; its CPU time mostly does not)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def bench_speed() -> None:
    from dualdob.cli.main import main

    period = 2 ** 16 / FS
    args = ["excite", "--band", "1-1000Hz", "--period", f"{period!r}s", "--lines", "log:200"]
    print(f"\n2. dualdob excite, 2^16 = 65536 samples per period ({period:g} s at 5 kHz), 1-1000 Hz log:200, "
          f"4 periods (load average {_load()} on {os.cpu_count()} cores: wall times scale with it)")
    with tempfile.TemporaryDirectory() as d:
        times, cpu = [], []
        for _ in range(5):
            c0 = _child_cpu()
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dualdob", *args, "-o", os.path.join(d, "c")], check=True,
                           capture_output=True)
            times.append(time.perf_counter() - t0)
            cpu.append(_child_cpu() - c0)
        print(f"   end to end (a fresh process, imports included), all four files: best {min(times):.3f} s, median "
              f"{np.median(times):.3f} s of 5 (target <= 1 s); user+sys CPU best {min(cpu):.3f} s, median "
              f"{np.median(cpu):.3f} s (load average now {_load()})")
        _floors()
        for label, kind in (("stepped sine (30 steps)", ["stepped-sine"]),
                            ("odd-odd, 2-400 Hz on a 1 Hz grid (random phases)",
                             ["odd-odd", "--band", "2-400Hz", "--df", "1Hz"])):
            best = math.inf
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "dualdob", "excite", *kind, "--formats", "h5", "-o",
                                os.path.join(d, "k")], check=True, capture_output=True)
                best = min(best, time.perf_counter() - t0)
            print(f"   end to end, {label}, --formats h5: best {best:.3f} s")
        for fmts in ("h5", "csv,mat,h,h5"):
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                try:
                    with contextlib.redirect_stdout(io.StringIO()):
                        main([*args, "--formats", fmts, "-o", os.path.join(d, "e")])
                except SystemExit as exc:
                    assert exc.code in (0, None), exc.code
                times.append(time.perf_counter() - t0)
            print(f"   in-process after import, --formats {fmts}: best {min(times):.3f} s, median {np.median(times):.3f} s")
        g = line_grid((1.0, 1000.0), FS, period_s=period, lines="log:200")
        t0 = time.perf_counter()
        e = design_multisine(g, 1.0, periods=4)
        print(f"   design alone: {time.perf_counter() - t0:.3f} s, crest factor {e.crest:.3f}, {g.bins.size} lines")
        for name, write in (("csv", lambda p: writers.write_csv(p, e, "V")), ("mat", lambda p: writers.write_mat(p, e, "V")),
                            ("h", lambda p: writers.write_header(p, e, "V")),
                            ("h5", lambda p: writers.write_skeleton(p, e, "acceleration"))):
            t0 = time.perf_counter()
            write(os.path.join(d, f"w.{name}"))
            print(f"   write {name:3s}: {time.perf_counter() - t0:.3f} s ({os.path.getsize(os.path.join(d, f'w.{name}')) / 1e6:.1f} MB)")


def _floors() -> None:
    """What a fresh process pays before ``excite`` computes: the interpreter with numpy and the
    command line (``dualdob --version``), and the libraries the command needs (scipy.optimize for
    the L-BFGS stages, with the scipy.fft it loads; h5py for the skeleton; scipy.io for the MAT-file),
    and the command's module with everything it imports at module level (what every kind pays)."""
    probes = (("dualdob --version", [sys.executable, "-m", "dualdob", "--version"]),
              ("python -c 'import numpy'", [sys.executable, "-c", "import numpy"]),
              ("+ scipy.optimize", [sys.executable, "-c", "import numpy, scipy.optimize"]),
              ("+ scipy.optimize, h5py, scipy.io", [sys.executable, "-c", "import numpy, scipy.optimize, h5py, scipy.io"]),
              ("the excite command's module (its imports)", [sys.executable, "-c", "import dualdob.cli.cmd_excite"]))
    parts = []
    for label, cmd in probes:
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            best = min(best, time.perf_counter() - t0)
        parts.append(f"{label} {best:.3f} s")
    print("   fresh-process floors (best of 3): " + "; ".join(parts))


def _prior() -> ModelFile:
    p = ga_from_rational(EQ34)
    params = {n: Param(float(v), GA_UNITS[n], (0.9 * v, 1.1 * v)) for n, v in zip(GA_PARAMS, p)}
    # fitted through the hold at FS, as the Monte Carlo's fits are: the plan uses the same model
    return ModelFile(Ga=FittedModel("Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))", params, EQ34,
                                    quality={"fit_band_hz": [1.0, 1000.0], "sampling_hz": FS}), Gp=None)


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
    gdef = line_grid((1.0, 1000.0), FS, period_s=1.0, lines=DEFAULT_LINES)     # excite's defaults for 1-1000 Hz
    msdef = design_multisine(gdef, 1.0, periods=int(T // 1.0) - 1)
    g1 = line_grid((1.0, 1000.0), FS, period_s=1.0, lines="log:200")
    w = d_optimal_weights(_prior(), g1.freq_hz, check_lines=8)     # as excite --shape-rule d-optimal
    gd = replace(g1, bins=g1.bins[w > 0])
    dopt = design_multisine(gd, 1.0, periods=int(T // 1.0) - 1, relative_amplitudes=np.sqrt(w[w > 0] / w.max()))
    truth = ga_from_rational(EQ34)
    print(f"\n3. Monte Carlo, {seeds} seeds: same time ({T:.1f} s) and peak (1 V); noise {density:g} rad/s^2/sqrt(Hz) "
          f"(sd {sd:.3g} per sample)")
    def low(e: Any) -> str:
        f = e.steps.freq_hz if e.grid is None else e.grid.freq_hz
        return f"{int(np.sum(f <= 10.0))} of {f.size} below 10 Hz"

    win = (ss.steps.stop - ss.steps.start) / FS
    print(f"   stepped sine: 30 steps 1-1000 Hz, {T:.1f} s ({low(ss)}, {100 * win[ss.steps.freq_hz <= 10].sum() / win.sum():.0f} % "
          f"of the measuring windows there); multisine (flat, default: excite --lines {DEFAULT_LINES}, 1 s period): "
          f"{gdef.bins.size} lines 1-1000 Hz ({low(msdef)}), crest {msdef.crest:.3f}, {msdef.periods} + 1 periods of 1 s; "
          f"multisine (flat, log:200): {g.bins.size} lines 1-1000 Hz (log:200 on a "
          f"0.5 Hz grid, {low(ms)}), crest {ms.crest:.3f}, {P} + 1 periods of 2 s; multisine (d-optimal, excite --shape "
          f"model.json --shape-rule d-optimal --df 1Hz): {gd.bins.size} lines at "
          f"{', '.join(f'{x:g}' for x in gd.freq_hz)} Hz, crest {dopt.crest:.3f}, {dopt.periods} + 1 periods of 1 s")
    rows = {}
    for name, e in (("stepped sine", ss), ("multisine (flat, default)", msdef), ("multisine (flat, log:200)", ms),
                    ("multisine (d-optimal)", dopt)):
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
        crb = np.array([plan.params[k].crb_sd for k in GA_PARAMS])
        rows[name] = (mc, pred)
        print(f"   {name} ({dt:.1f} s; line variances on >= {plan.min_dof} dof): param  MC sd  (rel)  predicted sd  "
              "MC/predicted  bound  MC/bound  bias/sd")
        for i, k in enumerate(GA_PARAMS):
            print(f"      {k:3s} {mc[i]:11.4g} ({100 * mc[i] / truth[i]:.3g} %) {pred[i]:11.4g} {mc[i] / pred[i]:8.3f} "
                  f"{crb[i]:11.4g} {mc[i] / crb[i]:8.3f} {(est[:, i].mean() - truth[i]) / mc[i]:8.2f}")
    a = rows["stepped sine"][0]
    for name in ("multisine (flat, default)", "multisine (flat, log:200)", "multisine (d-optimal)"):
        b = rows[name][0]
        print(f"   {name} sd / stepped-sine sd (MC): " + ", ".join(f"{k} {b[i] / a[i]:.3f}" for i, k in enumerate(GA_PARAMS)))
    worst = max(abs(mc / pr - 1).max() for mc, pr in rows.values())
    print(f"   largest |MC/predicted - 1|: {100 * worst:.1f} % (standard error of the MC sd "
          f"{100 / math.sqrt(2 * (seeds - 1)):.1f} %; the issue asks <= 10 %)")


def bench_velocity(seeds: int) -> None:
    a1, a2 = 3.6e-3, 1.8e-6
    T = ((a1 + math.sqrt(a1 * a1 - 4 * a2)) / 2, (a1 - math.sqrt(a1 * a1 - 4 * a2)) / 2)
    prior = ModelFile(Ga=None, Gp=FittedModel("1 / (s (T1 s + 1)(T2 s + 1))",
                                              {"T1": Param(T[0], "s", (0.9 * T[0], 1.1 * T[0])),
                                               "T2": Param(T[1], "s", (0.9 * T[1], 1.1 * T[1]))},
                                              gp_rational(1.0, a1, a2), quality={"fit_band_hz": [1.0, 300.0]}))
    density = 2e-3
    sd = density * math.sqrt(FS / 2)
    g = line_grid((1.0, 300.0), FS, period_s=1.0, lines="log:40")
    print(f"\n4. velocity experiment (Gp~ lag form, T1 = {T[0]:g} s, T2 = {T[1]:g} s): multisine of {g.bins.size} lines "
          f"1-300 Hz, 1 s period, noise {density:g} rad/s/sqrt(Hz) on w, {seeds} seeds")
    for P in (4, 16):
        e = design_multisine(g, 1.0, periods=P)
        n = np.arange(g.period_samples * P)
        wk = 2 * np.pi * g.freq_hz
        H = gp_response(1.0, a1, a2, wk) * 1j * wk
        y0 = sum(a * abs(h) * np.cos(2 * np.pi * k * n / g.period_samples + ph + np.angle(h))
                 for a, h, k, ph in zip(e.amplitudes, H, g.bins, e.phases))
        est = []
        for seed in range(seeds):
            y = y0 + sd * np.random.default_rng(seed).normal(size=y0.size)
            ex = Experiment("velocity", FS, "multisine", e.signal, y, period_samples=g.period_samples, excited_bins=g.bins)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DualdobWarning)   # chi2 warnings of the few-dof weights
                m = fit_gp_form(estimate_frf(ex), form="lag2")
            est.append([m.params["T1"].value, m.params["T2"].value])
        mc = np.std(est, axis=0, ddof=1)
        plan = plan_experiment(e, prior, lambda f: np.full(np.shape(f), density ** 2), "white", experiment="velocity")
        print(f"   {P} periods (line variances on {plan.min_dof} dof): param  MC sd  predicted sd  MC/predicted  bound  "
              "MC/bound")
        for i, k in enumerate(("T1", "T2")):
            q = plan.params[k]
            print(f"      {k} {mc[i]:11.4g} {q.sd:11.4g} {mc[i] / q.sd:8.3f} {q.crb_sd:11.4g} {mc[i] / q.crb_sd:8.3f}")
    print(f"   (standard error of the MC sd {100 / math.sqrt(2 * (seeds - 1)):.1f} %)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=400)
    ap.add_argument("--sections", default="1,2,3,4", help="comma list of the sections to run")
    ap.add_argument("--splice", type=Path, default=None,
                    help="replace the sections run in this record (bench/results/bench_excite.txt), keep the others")
    a = ap.parse_args()
    sections = {int(x) for x in a.sections.split(",")}
    t0 = time.perf_counter()
    print(f"machine: {_pf.system()} {_pf.machine()}, {os.cpu_count()} cores, Python {_pf.python_version()}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load average {_load()}")
    runs = {1: bench_crest, 2: bench_speed, 3: lambda: bench_mc(a.seeds), 4: lambda: bench_velocity(a.seeds)}
    out = {}
    for n in sorted(sections):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            runs[n]()
        out[n] = buf.getvalue().strip("\n")
        print(("" if n == 1 else "\n") + out[n])
    print(f"\n{time.perf_counter() - t0:.0f} s wall; load average at the end {_load()}")
    if a.splice is not None:
        _splice(a.splice, out)


def _splice(path: Path, new: dict[int, str]) -> None:
    """Rewrite the record at ``path`` with the sections in ``new`` (each from its ``N. `` line to
    the next section or the closing wall-time line), keep the others, and say so at the end."""
    lines = path.read_text().rstrip("\n").split("\n")
    starts = [i for i, ln in enumerate(lines) if re.match(r"\d\. |\d+ s wall", ln)]
    out = lines[:starts[0]]
    for i, j in zip(starts, starts[1:] + [len(lines)]):
        m = re.match(r"(\d)\. ", lines[i])
        block = lines[i:j]
        if m and int(m[1]) in new:
            block = new[int(m[1])].split("\n") + ([""] if block[-1] == "" else [])
        out += block
    # a note of an earlier re-run of only these sections no longer applies
    out = [ln for ln in out if not ((m := re.match(r"section\(s\) ([\d, ]+) re-run", ln))
                                    and {int(x) for x in m[1].split(", ")} <= set(new))]
    out.append(f"section(s) {', '.join(map(str, sorted(new)))} re-run {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} "
               f"(--sections ... --splice), load average {_load()}; the others from the run above")
    path.write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    main()
