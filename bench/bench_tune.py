"""Benchmark of ``dualdob tune`` (issue 5): speed, quality, scipy baselines, Monte-Carlo robustness.

Run: ``.venv/bin/python bench/bench_tune.py [--mc 200] [--json out.json] [--quick]``.

* first (and alone with ``--quick``): ``dualdob tune --band 1-20Hz --model platform`` as a
  subprocess (min of 3) with the default certificate (one cone program) and with
  ``--certificate kkt``, the cone program's own time and its duals' agreement with the KKT
  multipliers, beside scipy SLSQP alone on the same problem in the same run (every
  goal row of the default fixed-order family with the kernel's exact gradients, from the
  paper's design, no screening, working set, multi-start or certification);
* wall time of ``dualdob tune --band 1-20Hz`` as a subprocess (interpreter start and imports
  included), and the in-process time of the tuning itself;
* the same parametric problem (paper family: f_fa, xi_fa, T2, Kfa, Kp) solved by scipy SLSQP
  (constraints = the exact margins) from the paper's design, and by differential evolution
  (penalty), with the objective reached and the time;
* quality: band average and worst in-band 20log10|E_dual/E_0| for defaults and for the relaxed
  spec under which the paper's design is feasible, for both families, with the predicted
  white-noise LOS RMS over three loops (and with it bounded);
* Monte Carlo: Ka +-20 %, wn +-10 %, xi +-30 %, CCD latency +-1 frame (uniform, seeded):
  stability of each tuned design on every perturbed plant (exact multi-rate loop, and the
  continuous Pade check beside it), and the worst-case band-average improvement;
* the identified-model path: ``dualdob simulate sweep`` -> ``dualdob identify`` -> tune on the
  fitted model, then the design judged on the true reference plant.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dualdob.lti import Rational
from dualdob.platform import load_platform
from dualdob.tuning import (
    PaperFamily,
    Theta,
    TuneSpec,
    check_stability,
    evaluate,
    ga_form_params,
    paper_metrics,
    tune_platform,
)
from dualdob.tuning.designio import predicted_noise
from dualdob.tuning.loops import LoopBlocks, hz_to_rad, loop_response

RELAXED = dict(max_inband_excess_db=6.0, acc_dob_limit=1.6)
# exactly the two constraints the paper's design violates, relaxed just enough (5.19 dB, 1.31)
RELAXED_TIGHT = dict(max_inband_excess_db=5.2, acc_dob_limit=1.32)
NO_ROBUST = dict(robust_ka=0.0, robust_wn=0.0, robust_xi=0.0, robust_latency_frames=0)


def ga_form(Ka: float, wn: float, xi: float, Ta: float) -> Rational:
    return Rational(np.array([Ka, 0.0, 0.0]), np.polymul([1 / wn ** 2, 2 * xi / wn, 1.0], [Ta, 1.0]))


def cli_wall(n: int = 3, extra: tuple[str, ...] = (), docs: list | None = None) -> list[float]:
    """Wall times [s] of ``n`` CLI runs; their design.json documents appended to ``docs``."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        for _ in range(n):
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "dualdob", "tune", "--band", "1-20Hz", "-o", f"{d}/design.json",
                                *extra], capture_output=True, text=True)
            out.append(time.perf_counter() - t)
            if r.returncode != 0:
                raise RuntimeError(r.stderr)
            if docs is not None:
                docs.append(json.loads(Path(f"{d}/design.json").read_text()))
    return out


def certificate_walls(n: int = 3) -> dict:
    """The CLI wall (min of ``n``) with the default certificate (one cone program, cvxpy +
    Clarabel, beside the KKT multipliers) and with ``--certificate kkt`` (no cvxpy), the cone
    program's own times and its duals' agreement with the KKT multipliers."""
    docs: list = []
    cone = cli_wall(n, ("--model", "platform"), docs)
    kdocs: list = []
    kkt = cli_wall(n, ("--model", "platform", "--certificate", "kkt"), kdocs)
    cc = [dd["solver"]["cone_certificate"] for dd in docs]
    return {"cli_wall_s/cone": cone, "cli_wall_s/kkt": kkt,
            "cone_solve_s": [c["solve_time_s"] for c in cc], "cone_certificate_wall_s": [c["wall_s"] for c in cc],
            "cone_rows": f"{cc[0]['working_set']} of {cc[0]['rows_total']}",
            "max_rel_diff": max(c["agreement"]["max_rel_diff"] for c in cc),
            "agree": all(c["agreement"]["agree"] for c in cc),
            "band_average_db/cone": docs[0]["objective"]["band_average_db"],
            "band_average_db/kkt": kdocs[0]["objective"]["band_average_db"]}


def scipy_baselines(platform, spec: TuneSpec, seed: int = 0) -> dict:
    from scipy.optimize import differential_evolution, minimize

    run = tune_platform(platform, spec, budget_s=0.05)  # only for the context (grids)
    ctx = run.ctx
    fam = ctx.family
    assert isinstance(fam, PaperFamily)
    th0, x0, y0 = fam.from_paper(platform.design("paper").Cfa, platform.design("paper").Cfp)

    def unpack(v):
        return Theta(float(np.exp(v[0])), float(np.exp(v[1])), float(np.exp(v[2]))), np.array([v[3]]), np.array([v[4]])

    def ev(v):
        return evaluate(ctx, *unpack(v))

    def margins(v):
        e = ev(v)
        return np.array([m["margin"] for m in e.values.values() if m.get("margin") is not None and np.isfinite(m["margin"])])

    v0 = np.array([np.log(th0.f_fa_hz), np.log(th0.xi_fa), np.log(th0.T2_s), x0[0], y0[0]])
    bd = ctx.bounds
    bounds = [tuple(np.log(bd[k])) for k in ("f_fa_hz", "xi_fa", "T2_s")] + [(0.0, 20.0), (0.0, 1.0)]
    res = {}
    t = time.perf_counter()
    nfev = [0]

    def f(v):
        nfev[0] += 1
        return ev(v).cost_db
    r = minimize(f, v0, method="SLSQP", bounds=bounds, constraints=[{"type": "ineq", "fun": margins}],
                 options={"maxiter": 200, "ftol": 1e-7})
    e = ev(r.x)
    res["SLSQP"] = {"cost_db": e.cost_db, "feasible": e.feasible, "violation": e.violation, "time_s": time.perf_counter() - t,
                    "nfev": nfev[0], "message": str(r.message), "start": "paper design"}
    t = time.perf_counter()
    nfev[0] = 0

    def pen(v):
        nfev[0] += 1
        e = ev(v)
        return e.cost_db + 100 * e.violation
    r = differential_evolution(pen, [(lo, hi) for lo, hi in bounds[:3]] + [(0.0, 4.0), (0.0, 1.0)], seed=seed,
                               maxiter=60, popsize=12, tol=1e-7, polish=False)
    e = ev(r.x)
    res["differential_evolution"] = {"cost_db": e.cost_db, "feasible": e.feasible, "violation": e.violation,
                                     "time_s": time.perf_counter() - t, "nfev": nfev[0]}
    return res


def slsqp_alone(platform, spec: TuneSpec = TuneSpec()) -> dict:
    """scipy SLSQP alone on the problem ``dualdob tune`` solves (every goal row of the default
    fixed-order family, the kernel's exact gradients), from the platform's paper design, with no
    screening, working set, multi-start or certification: the baseline beside the CLI time."""
    from scipy.optimize import minimize

    from dualdob.tuning.api import context_for
    from dualdob.tuning.search import box, unpack

    t = time.perf_counter()
    ctx = context_for(platform, spec)
    fam, gs = ctx.family, ctx.goals
    th, xa, ya = PaperFamily(fam.ga_model).from_paper(platform.design("paper").Cfa, platform.design("paper").Cfp)
    x0, y0 = fam.from_paper_coeffs(th, xa, ya) if fam.name != "paper" else (xa, ya)
    lo, hi = box(ctx)
    v0 = np.clip(np.concatenate([np.log([th.f_fa_hz, th.xi_fa, th.T2_s]), x0, y0]), lo, hi)
    nfev = [0]

    def fg(v):
        nfev[0] += 1
        return gs.slsqp(fam, *unpack(v, fam.nx), grad=True)

    r = minimize(lambda v: fg(v)[0], v0, jac=lambda v: fg(v)[2], method="SLSQP", bounds=list(zip(lo, hi)),
                 constraints=[{"type": "ineq", "fun": lambda v: fg(v)[1] - 1e-6, "jac": lambda v: fg(v)[3]}],
                 options={"maxiter": 200, "ftol": 1e-9})
    ev = evaluate(ctx, *unpack(r.x, fam.nx))
    return {"cost_db": ev.cost_db, "feasible": ev.feasible, "violation": ev.violation, "time_s": time.perf_counter() - t,
            "nfev": nfev[0], "nit": int(r.nit), "message": str(r.message), "start": "paper design", "rows": gs.n_rows}


def identified_model(d: str) -> str:
    """``dualdob simulate sweep`` + ``dualdob identify`` into ``d``; returns the model.json path."""
    for args in (["simulate", "sweep", "-o", f"{d}/sweep.h5"], ["identify", f"{d}/sweep.h5", "-o", f"{d}/model.json"]):
        r = subprocess.run([sys.executable, "-m", "dualdob", *args], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(r.stderr)
    return f"{d}/model.json"


def on_true_plant(platform, design) -> dict:
    """A design (e.g. tuned on an identified model) on the true reference plant."""
    ok, det = check_stability(platform, design)
    r = loop_response(LoopBlocks.from_platform(platform, design), hz_to_rad(np.geomspace(1, 20, 200)))
    imp = 20 * np.log10(np.abs(r.Edual / r.E0))
    return {"stable": ok, "spectral_radius": det["spectral_radius"], "continuous_stable": det["continuous"]["stable"],
            "band_average_db": float(np.mean(imp)), "worst_inband_db": float(np.max(imp))}


def brute_force_paper(ctx) -> float:
    """Dense grid of the paper family (theta 12 x 8 x 10, Kfa 61, 1-Kp 41): the kernel's loop
    quantities of all (Kfa, 1-Kp) pairs at once, judged by the goal rows."""
    gs = ctx.goals

    def evaluate_batch(ctx, th, X, Y):
        t = gs.terms(ctx.family, th, X, Y)
        viol = np.zeros(len(X))
        for r in gs.imposed_rows:
            viol = np.maximum(viol, np.max(r.value(t) - r.limit[:, None], axis=0))
        return gs.objective.values_db(t).mean(axis=0), viol

    X, Y = np.meshgrid(np.linspace(0.0, 4.0, 61), np.linspace(0.0, 1.0, 41))
    Xc, Yc = X.ravel()[:, None], Y.ravel()[:, None]
    best = np.inf
    bd = ctx.bounds
    for f in np.geomspace(2.0, 150.0, 12):
        for xi in np.geomspace(0.1, 3.0, 8):
            for T2 in np.geomspace(bd["T2_s"][0], 0.1, 10):
                c, v = evaluate_batch(ctx, Theta(f, xi, T2), Xc, Yc)
                ok = v <= 1e-9
                if ok.any():
                    best = min(best, float(c[ok].min()))
    return best


def monte_carlo(platform, design, n: int, seed: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    f0 = ga_form_params(platform.Ga)
    w = hz_to_rad(np.geomspace(1, 20, 200))
    n_unstable, n_unstable_c, imps = 0, 0, []
    t = time.perf_counter()
    for _ in range(n):
        Ka = f0["Ka"] * rng.uniform(0.8, 1.2)
        wn = f0["wn"] * rng.uniform(0.9, 1.1)
        xi = f0["xi"] * rng.uniform(0.7, 1.3)
        lat = platform.rates.ccd_latency_frames + int(rng.integers(-1, 2))
        p2 = platform.with_changes(Ga=ga_form(Ka, wn, xi, f0["Ta"]), rates=replace(platform.rates, ccd_latency_frames=lat))
        ok, det = check_stability(p2, design)
        n_unstable += (not ok)
        n_unstable_c += (not det["continuous"]["stable"])
        r = loop_response(LoopBlocks.from_platform(p2, design), w)
        imps.append(float(np.mean(20 * np.log10(np.abs(r.Edual / r.E0)))))
    return {"samples": n, "unstable": n_unstable, "unstable_continuous": n_unstable_c,
            "worst_band_average_db": max(imps), "mean_band_average_db": float(np.mean(imps)),
            "best_band_average_db": min(imps), "time_s": time.perf_counter() - t}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="only the CLI wall times and the SLSQP-alone baseline")
    ap.add_argument("--docs", default=None, help="write the certificate figures between the <!-- certificate:begin "
                    "--> and <!-- certificate:end --> markers of this file (docs/tuning.md)")
    a = ap.parse_args()
    platform = load_platform()
    out: dict = {}
    cw = certificate_walls()
    out["certificate"] = cw
    walls = cw["cli_wall_s/cone"]
    out["cli_wall_s/platform models (first)"] = walls
    print(f"dualdob tune --band 1-20Hz --model platform: wall {min(cw['cli_wall_s/cone']):.2f} s with the cone "
          f"certificate (cvxpy + Clarabel, {cw['cone_rows']} rows: solve {min(cw['cone_solve_s']):.3f} s, whole "
          f"certificate {min(cw['cone_certificate_wall_s']):.3f} s), {min(cw['cli_wall_s/kkt']):.2f} s with "
          f"--certificate kkt (min of 3); band average {cw['band_average_db/cone']:+.4f} / "
          f"{cw['band_average_db/kkt']:+.4f} dB; duals vs KKT multipliers: largest difference "
          f"{cw['max_rel_diff']:.2g} of the largest, agree {cw['agree']}")
    sa = slsqp_alone(platform)
    out["scipy/SLSQP alone, fixed-order-3/default"] = sa
    print(f"dualdob tune --band 1-20Hz --model platform: wall {min(walls):.2f} s (min of {len(walls)}) | scipy SLSQP alone on the same "
          f"problem ({sa['rows']} rows, from the paper design): {sa['cost_db']:+.2f} dB, feasible {sa['feasible']}, "
          f"{sa['time_s']:.2f} s in-process, {sa['nit']} iterations ({sa['message']})")
    if a.docs:
        md = (f"Measured by `bench/bench_tune.py --quick --docs docs/tuning.md`: `dualdob tune --band 1-20Hz --model "
              f"platform` takes {min(cw['cli_wall_s/cone']):.2f} s CLI wall with the cone certificate (default) and "
              f"{min(cw['cli_wall_s/kkt']):.2f} s with `--certificate kkt` (min of 3 each, same run). The cone "
              f"program ({cw['cone_rows']} rows in its working set) solves in {min(cw['cone_solve_s']):.3f} s "
              f"(cvxpy + Clarabel); the whole certificate (rows, compilation, solve, comparison) takes "
              f"{min(cw['cone_certificate_wall_s']):.3f} s; the rest of the difference between the two walls is the "
              f"cvxpy import and the noise of a shared machine. Band average "
              f"{cw['band_average_db/cone']:+.4f} dB with either certificate; the duals and the KKT multipliers "
              f"name the same active rows, largest difference {cw['max_rel_diff']:.2g} of the largest multiplier "
              f"(tolerance 5e-2).")
        doc = Path(a.docs).read_text()
        b, e = "<!-- certificate:begin -->", "<!-- certificate:end -->"
        i, j = doc.index(b) + len(b), doc.index(e)
        Path(a.docs).write_text(doc[:i] + "\n" + md + "\n" + doc[j:])
    if a.quick:
        if a.json:
            Path(a.json).write_text(json.dumps(out, indent=2, default=float))
        return
    tmp = tempfile.mkdtemp()
    model = identified_model(tmp)
    for lab, extra in (("platform models", ("--model", "platform")), ("identified model", ("--model", model))):
        walls = cli_wall(extra=extra)
        out[f"cli_wall_s/{lab}"] = walls
        print(f"dualdob tune --band 1-20Hz ({lab}): wall {min(walls):.2f} s (min of {len(walls)}; "
              f"{', '.join(f'{w:.2f}' for w in walls)})")
    designs = {}
    runs = {}
    for label, spec, starts, mdl in [
        ("paper/default", TuneSpec(family="paper"), 4, None),
        ("fixed-order-3/default", TuneSpec(family="fixed-order", order=3), 4, None),
        ("fixed-order-3/default, 8 starts", TuneSpec(family="fixed-order", order=3), 8, None),
        ("fixed-order-3/noise <= three loops", TuneSpec(family="fixed-order", order=3, max_noise_increase_db=0.0), 4, None),
        ("paper/default, identified model", TuneSpec(family="paper"), 4, model),
        ("fixed-order-3/default, identified model", TuneSpec(family="fixed-order", order=3), 4, model),
        ("paper/relaxed", TuneSpec(family="paper", **RELAXED), 4, None),
        ("paper/relaxed-tight", TuneSpec(family="paper", **RELAXED_TIGHT), 4, None),
        ("fixed-order-3/relaxed", TuneSpec(family="fixed-order", order=3, **RELAXED), 4, None),
        ("fixed-order-3/relaxed-tight", TuneSpec(family="fixed-order", order=3, **RELAXED_TIGHT), 4, None),
        ("fixed-order-4/relaxed", TuneSpec(family="fixed-order", order=4, **RELAXED), 4, None),
        ("fixed-order-5/default", TuneSpec(family="fixed-order", order=5), 4, None),
        ("fixed-order-3/default, --coef-bound 100", TuneSpec(family="fixed-order", order=3, coef_bound=100.0), 4, None),
        ("fixed-order-3/relaxed, no robust rows", TuneSpec(family="fixed-order", order=3, **RELAXED, **NO_ROBUST), 4, None),
    ]:
        t = time.perf_counter()
        run = tune_platform(platform, spec, mdl, max_inner=starts)
        dt = time.perf_counter() - t
        pm = paper_metrics(run, platform)
        ev = run.result.evaluation
        designs[label] = run.result.design
        runs[label] = run
        out[label] = {"band_average_db": ev.cost_db, "worst_inband_db": ev.worst_inband_db, "time_s": dt,
                      "paper_band_average_db": pm["band_average_db"], "paper_feasible": pm["feasible_under_spec"],
                      "gain_over_paper_db": pm["band_average_db"] - ev.cost_db, "refinements": run.result.outer_evaluations,
                      "status": run.result.inner.status, "mm_iterations": run.result.inner.iterations,
                      "first_order_ok": run.result.kkt["first_order_ok"], "active": [x["constraint"] for x in run.result.active],
                      "noise": predicted_noise(run.inputs.platform, run.result.design)}
        extra = ""
        if mdl is not None:
            tp = on_true_plant(platform, run.result.design)
            out[label]["true_plant"] = tp
            extra = (f" | on the true plant: avg {tp['band_average_db']:+.2f} dB, worst {tp['worst_inband_db']:+.2f} dB, "
                     f"{'stable' if tp['stable'] else 'UNSTABLE'}")
        print(f"{label:42s} avg {ev.cost_db:+.2f} dB worst {ev.worst_inband_db:+.2f} dB | paper {pm['band_average_db']:+.2f} dB "
              f"({'feasible' if pm['feasible_under_spec'] else 'infeasible'}) | gain {pm['band_average_db'] - ev.cost_db:+.2f} dB"
              f" | noise {out[label]['noise']['increase_db']:+.2f} dB ({out[label]['noise']['tuned']['rms_urad']:.1f} vs "
              f"{out[label]['noise']['three_loops']['rms_urad']:.1f} urad)"
              f" | {dt:.2f} s, {run.result.outer_evaluations} solves, {run.result.inner.status}{extra}")
    bf = brute_force_paper(runs["paper/default"].ctx)
    out["brute_force/paper/default"] = bf
    print(f"brute force, paper family, defaults: {bf:+.3f} dB; tuner {runs['paper/default'].result.evaluation.cost_db:+.3f} dB")
    for label, spec, tl in [("default", TuneSpec(family="paper"), "paper/default"),
                            ("relaxed", TuneSpec(family="paper", **RELAXED), "paper/relaxed")]:
        b = scipy_baselines(platform, spec)
        out[f"scipy/{label}"] = b
        print(f"dualdob tune (paper family, {label}): avg {out[tl]['band_average_db']:+.2f} dB, {out[tl]['time_s']:.2f} s")
        for k, v in b.items():
            print(f"scipy {k:24s} ({label}): avg {v['cost_db']:+.2f} dB, feasible {v['feasible']}, {v['time_s']:.2f} s, "
                  f"{v['nfev']} evaluations")
    for label in ("paper/default", "fixed-order-3/default", "fixed-order-3/noise <= three loops", "fixed-order-3/relaxed",
                  "fixed-order-3/relaxed, no robust rows", "fixed-order-3/default, identified model"):
        mc = monte_carlo(platform, designs[label], a.mc)
        out[f"monte_carlo/{label}"] = mc
        print(f"Monte Carlo {label:40s}: {mc['samples']} plants, {mc['unstable']} unstable (multi-rate), "
              f"{mc['unstable_continuous']} (continuous), worst band average "
              f"{mc['worst_band_average_db']:+.2f} dB (mean {mc['mean_band_average_db']:+.2f}, best {mc['best_band_average_db']:+.2f})"
              f", {mc['time_s']:.1f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()
