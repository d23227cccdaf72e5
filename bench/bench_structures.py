"""Benchmark of the model structures (not a test): Monte Carlo accuracy of every structure on a plant of
that structure, and the wall time of ``identify --ga-form auto`` on the demo's sweep.

Run: ``.venv/bin/python bench/bench_structures.py [--seeds 100]``

1. Time-domain Monte Carlo per structure: stepped-sine time series (steady-state sinusoids of the
   plant plus white output noise, seeded), ``estimate_frf`` (per-line variance from the periods) and
   the structure's fit per seed; for every parameter the sample standard deviation over the square
   root of the Cramér–Rao bound of the true per-line variance ``4 sd^2 / N`` (``|U| = 1``), and the
   coverage of the 95 % intervals. Targets: sd/sqrt(CRB) in 0.9-1.15, coverage in 0.9-0.98.
2. ``identify`` on the demo's sweep (``simulate_sweep(seed=0)``, the stepped sine of ``dualdob
   simulate sweep``), best of 5 after one warm-up, in one run: today's options (``--ga-form
   paper --gp-form lag2``) against ``--ga-form auto`` (and the default ``--gp-form auto``).
   Target: auto <= 2x.
"""

from __future__ import annotations

import argparse
import os
import platform as _pf
import time
from dataclasses import replace

import numpy as np

from dualdob.app.api import simulate_sweep
from dualdob.lti import Rational
from dualdob.platform import load_platform
from dualdob.sysid import crb_ga, crb_gp, estimate_frf, fit_ga, identify
from dualdob.sysid.fit import fit_gp
from dualdob.sysid.forms import ga_from_rational, gp_jacobian
from dualdob.sysid.gpform import fit_gp_resonant, resonant_from_a
from dualdob.sysid.structfit import crb_structure, fit_structure, physical_params
from dualdob.sysid.structures import parse_structure, rational_from_params, response
from dualdob.sysid.synthetic import stepped_sine
from dualdob.sysid.wls import fisher_covariance, stacked

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))


class _Delayed:
    """``g(s) e^{-s delay}`` for the steady-state stepped sine (it only evaluates ``g(j w)``)."""

    def __init__(self, st, p):
        self.st, self.p = st, p

    def __call__(self, s):
        return response(self.st, self.p, np.atleast_1d(s).imag)[0] if np.ndim(s) == 0 else \
            response(self.st, self.p, np.asarray(s).imag)


def _experiment(g, f, sd, seed, name="acceleration"):
    e = stepped_sine(g, name, f, fs_hz=5000.0, method="steady", settle_s=0.0, min_window_s=0.2, min_periods=16,
                     noise_sd=sd, seed=seed)
    return e, 4 * sd**2 / (e.step_stop - e.step_start).astype(float)


def _row(name, est, cov, truth, crb_sd, names):
    est, cov = np.array(est), np.array(cov)
    out = []
    for i, k in enumerate(names):
        s = est[:, i].std(ddof=1)
        out.append((k, cov[:, i].mean(), s / crb_sd[i]))
    ratios = [r[2] for r in out]
    covs = [r[1] for r in out]
    ok = all(0.9 <= r <= 1.15 for r in ratios) and all(0.9 <= c <= 0.98 for c in covs)
    print(f"   {name:22s} sd/sqrt(CRB) {min(ratios):.3f}-{max(ratios):.3f}, coverage {min(covs):.3f}-{max(covs):.3f}"
          f"  {'within targets' if ok else 'OUTSIDE targets'}")
    print("      " + ", ".join(f"{k} {c:.2f}/{r:.2f}" for k, c, r in out))
    return ok


def mc_structure(spec, p, f, sd, seeds):
    st = parse_structure(spec)
    g = rational_from_params(st, p) if not st.delay else _Delayed(st, np.asarray(p, float))
    est, cov, var = [], [], None
    names = None
    for seed in range(seeds):
        e, var = _experiment(g, f, sd, seed)
        m = fit_structure(estimate_frf(e), st)
        names = list(m.params)
        truth = np.asarray(p, float)
        est.append([m.params[k].value for k in names])
        cov.append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1] for k, t in zip(names, truth)])
    st_c = st
    p_int = np.asarray(p, float)
    if st.kind == "rational":
        w = 2 * np.pi * f
        st_c = replace(st, w_ref=float(np.sqrt(w[0] * w[-1])))
        _, d = physical_params(st_c, np.ones(len(p)))
        p_int = np.asarray(p, float) / d
    crb = np.sqrt(np.diag(crb_structure(st_c, p_int, f, var)))
    return _row(spec, est, cov, p, crb, names)


def mc_paper(f, sd, seeds):
    truth = ga_from_rational(EQ34)
    est, cov = [], []
    for seed in range(seeds):
        e, var = _experiment(EQ34, f, sd, seed)
        m = fit_ga(estimate_frf(e))
        est.append([m.params[k].value for k in ("Ka", "wn", "xi", "Ta")])
        cov.append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1] for k, t in zip(("Ka", "wn", "xi", "Ta"), truth)])
    crb = np.sqrt(np.diag(crb_ga(truth, f, var)))
    return _row("paper", est, cov, truth, crb, ["Ka", "wn", "xi", "Ta"])


def mc_gp(form, f, sd, seeds):
    """lag2 (T1 = 6 ms, T2 = 0.8 ms) or resonant (wv = 2 pi 40 rad/s, xv = 0.4): velocity data ``w/v``."""
    if form == "lag2":
        a1, a2 = 0.0068, 0.006 * 0.0008
    else:
        wv, xv = 2 * np.pi * 40, 0.4
        a1, a2 = 2 * xv / wv, 1 / wv**2
    gv = Rational(np.array([1.0]), np.array([a2, a1, 1.0]))
    est, cov = [], []
    for seed in range(seeds):
        e, var = _experiment(gv, f, sd, seed, name="velocity")
        E = estimate_frf(e)
        m = fit_gp(E) if form == "lag2" else fit_gp_resonant(E)
        names = ["T1", "T2"] if form == "lag2" else ["wv", "xv"]
        if form == "lag2":
            sq = np.sqrt(a1**2 - 4 * a2)
            truth = [(a1 + sq) / 2, (a1 - sq) / 2]
        else:
            truth = list(resonant_from_a(a1, a2)[:2])
        est.append([m.params[k].value for k in names])
        cov.append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1] for k, t in zip(names, truth)])
    w = 2 * np.pi * f
    # the CRB of (a1, a2) on theta/v = (w/v)/s lines (variance / w^2), mapped by the delta method
    if form == "lag2":
        C = crb_gp(1.0, truth[0], truth[1], f, var / w**2)
        J = np.array([[(1 + a1 / sq) / 2, -1 / sq], [(1 - a1 / sq) / 2, 1 / sq]])
    else:
        Jf = gp_jacobian(1.0, a1, a2, w)[:, [1, 2]]
        C = fisher_covariance(stacked(Jf, np.sqrt(var / w**2 / 2)))[0]
        J = resonant_from_a(a1, a2)[2]
    crb = np.sqrt(np.diag(J @ C @ J.T))
    return _row(f"Gp {form}", est, cov, truth, crb, names)


def mc_gp_rational(f, sd, seeds):
    """rational:2/1 of the velocity object (Gp~ = R/s) on a plant of that structure."""
    st = replace(parse_structure("rational:2/1", option="--gp-form"), integrator=True)
    p = np.array([2 * np.pi * 30 * 2 * np.pi * 60, 2 * np.pi * 10, (2 * np.pi * 30) ** 2 * 2, 2 * np.pi * 30 * 0.8])
    # w/v = (b1 s + b0) / (s^2 + a1 s + a0): DC gain b0/a0 = ... (any values of the structure will do)
    gv = Rational(np.array([p[1], p[0]]), np.array([1.0, p[3], p[2]]))
    est, cov = [], []
    for seed in range(seeds):
        e, var = _experiment(gv, f, sd, seed, name="velocity")
        m = fit_structure(estimate_frf(e), st, what="Gp fit", gain_unit="1", from_velocity=True, min_lines=6)
        names = list(m.params)
        est.append([m.params[k].value for k in names])
        cov.append([m.params[k].ci95[0] <= t <= m.params[k].ci95[1] for k, t in zip(names, p)])
    w = 2 * np.pi * f
    st_c = replace(st, w_ref=float(np.sqrt(w[0] * w[-1])))
    _, d = physical_params(st_c, np.ones(p.size))
    crb = np.sqrt(np.diag(crb_structure(st_c, p / d, f, var / w**2)))
    return _row("Gp rational:2/1", est, cov, p, crb, names)


def bench_wall():
    P = load_platform()
    sw = simulate_sweep(P, seed=0)

    def best(**kw):
        identify(sw, platform=P, **kw)
        t = []
        for _ in range(5):
            t0 = time.perf_counter()
            identify(sw, platform=P, **kw)
            t.append(time.perf_counter() - t0)
        return min(t)

    today = best(ga_form="paper", gp_form="lag2")
    auto = best(ga_form="auto")
    chosen = identify(sw, platform=P, ga_form="auto").model.Ga.quality["form_choice"]["chosen"]
    print(f"\n2. identify on the demo's sweep (best of 5, one run): today's options {today:.3f} s, "
          f"--ga-form auto {auto:.3f} s (chose {chosen}): ratio {auto / today:.2f} (target <= 2); "
          f"load average {os.getloadavg()[0]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--wall-only", action="store_true", help="only part 2 (the auto wall time)")
    a = ap.parse_args()
    print(f"machine: {_pf.machine()}, {os.cpu_count()} cores, Python {_pf.python_version()}")
    if a.wall_only:
        bench_wall()
        return
    f = np.geomspace(1, 300, 30)
    sd = 0.05
    print(f"\n1. time-domain Monte Carlo, {a.seeds} seeds per structure, stepped-sine lines 1-300 Hz (Gp: 1-100 Hz), "
          f"output noise sd {sd} (Gp: 2e-3)")
    t0 = time.perf_counter()
    ok = [mc_paper(f, sd, a.seeds),
          mc_structure("modes:1", [50.0, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04], np.geomspace(5, 100, 40), 0.5, a.seeds),
          mc_structure("modes:1+lag+delay", [50.0, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04, 3e-4, 2e-4],
                       np.geomspace(5, 300, 40), 0.5, a.seeds),
          mc_structure("modes:1+spring+lag", [0.002, 41.5, 0.35, 2 * np.pi * 60, 0.05, 2 * np.pi * 80, 0.05, 3.5e-4],
                       np.geomspace(1, 300, 40), sd / 10, a.seeds),
          mc_structure("modes:2", [50.0, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04, 2 * np.pi * 100, 0.05,
                                   2 * np.pi * 150, 0.05], np.geomspace(5, 300, 50), 0.5, a.seeds),
          mc_structure("rational:3/2", list(np.concatenate([EQ34.num[::-1] / EQ34.den[0], EQ34.den[1:][::-1] / EQ34.den[0]])),
                       f, sd, a.seeds),
          mc_gp("lag2", np.geomspace(1, 100, 25), 2e-3, a.seeds),
          mc_gp("resonant", np.geomspace(1, 100, 25), 2e-3, a.seeds),
          mc_gp_rational(np.geomspace(1, 100, 25), 2e-3, a.seeds)]
    print(f"   {sum(ok)} of {len(ok)} structures within both targets; {time.perf_counter() - t0:.0f} s")
    bench_wall()


if __name__ == "__main__":
    main()
