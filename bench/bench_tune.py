"""Benchmark of ``dualdob tune``: speed, quality, scipy baselines, Monte-Carlo robustness.

Run: ``.venv/bin/python bench/bench_tune.py [--mc 200] [--json out.json] [--quick] [--docs docs/tuning.md]``.

``--baseline REF`` (e.g. ``da834ec``) runs only the speed ratio: ``dualdob tune --band 1-20Hz``
of this checkout alternated with commit REF (a ``git archive`` of it on ``PYTHONPATH``) on the
platform's models and on one identified model.json, min of 3 CLI walls each, and the ablation of
the confidence region's speed changes; it writes ``bench/results/bench_tune_baseline.txt`` and,
with ``--docs``, the ``region-speed`` block.

With ``--docs`` the figures are written into that file between ``<!-- NAME:begin -->`` and
``<!-- NAME:end -->`` markers: ``certificate`` always, and with the full run (not ``--quick``)
the ``figures-*`` blocks (:func:`figures_md`), so that no figure of docs/tuning.md is typed.
``--render out.json --docs docs/tuning.md`` writes the ``figures-*`` blocks again from the
``--json`` record of an earlier full run, without running anything.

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
  fitted model, then the design judged on the true reference plant;
* the cross-check in simulation: ``dualdob.sim.verify`` (the discrete multi-rate simulator that
  ``dualdob verify`` runs) of the default design and of the paper's, beside the predicted
  rejection.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dualdob.gaform import ga_rational
from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.platform import load_platform
from dualdob.sim import verify
from dualdob.tuning import (
    PaperFamily,
    RunOptions,
    Stages,
    Theta,
    TuneSpec,
    check_stability,
    evaluate,
    ga_form_params,
    paper_metrics,
    tune_compensators,
)
from dualdob.tuning import problem as tuning_problem
from dualdob.tuning.designio import predicted_noise
from dualdob.tuning.problem import dense_check
from dualdob.tuning.promises import region_rows

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run import machine  # noqa: E402 - bench/run.py, the machine line of every record

RELAXED = dict(max_inband_excess_db=6.0, acc_dob_limit=1.6)
# the in-band excess and the ACC-DOB limit relaxed to just above the paper's design's own values
# of those two rows; whether that makes it feasible is in the table (paper_feasible, paper_violated)
RELAXED_TIGHT = dict(max_inband_excess_db=5.2, acc_dob_limit=1.32)
NO_ROBUST = dict(robust_ka=0.0, robust_wn=0.0, robust_xi=0.0, robust_latency_frames=0)
# the verify cross-check: dualdob verify's default frequencies, 10 s per run, 0.01 rad base motion
VERIFY = dict(freqs_hz=(1.0, 2.0, 3.0, 10.0), amplitude=1e-2, duration_s=10.0, seed=0)

# (label in ``out``, row name in docs/tuning.md, spec, starts, on the identified model)
RUNS = [
    ("paper/default", "paper family, defaults", TuneSpec(family="paper"), 4, False),
    ("fixed-order-3/default", "**fixed-order N=3, defaults (the default)**", TuneSpec(family="fixed-order", order=3), 4,
     False),
    ("fixed-order-3/default, 8 starts", "fixed-order N=3, defaults, 8 starts", TuneSpec(family="fixed-order", order=3), 8,
     False),
    ("fixed-order-3/noise <= three loops", "fixed-order N=3, `--max-noise-increase-db 0`",
     TuneSpec(family="fixed-order", order=3, max_noise_increase_db=0.0), 4, False),
    ("paper/default, identified model", "paper family, defaults, identified model", TuneSpec(family="paper"), 4, True),
    ("fixed-order-3/default, identified model", "fixed-order N=3, defaults, identified model",
     TuneSpec(family="fixed-order", order=3), 4, True),
    ("paper/relaxed", "paper family, relaxed", TuneSpec(family="paper", **RELAXED), 4, False),
    ("paper/relaxed-tight", "paper family, relaxed just enough", TuneSpec(family="paper", **RELAXED_TIGHT), 4, False),
    ("fixed-order-3/relaxed", "fixed-order N=3, relaxed", TuneSpec(family="fixed-order", order=3, **RELAXED), 4, False),
    ("fixed-order-3/relaxed-tight", "fixed-order N=3, relaxed just enough",
     TuneSpec(family="fixed-order", order=3, **RELAXED_TIGHT), 4, False),
    ("fixed-order-4/relaxed", "fixed-order N=4, relaxed", TuneSpec(family="fixed-order", order=4, **RELAXED), 4, False),
    ("fixed-order-5/default", "fixed-order N=5, defaults", TuneSpec(family="fixed-order", order=5), 4, False),
    ("fixed-order-3/default, --coef-bound 100", "fixed-order N=3, defaults, `--coef-bound 100`",
     TuneSpec(family="fixed-order", order=3, coef_bound=100.0), 4, False),
    ("fixed-order-3/relaxed, no robust rows", "fixed-order N=3, relaxed, no robust-set rows",
     TuneSpec(family="fixed-order", order=3, **RELAXED, **NO_ROBUST), 4, False),
]
ROW_NAME = {lab: name for lab, name, *_ in RUNS}


def prose_name(lab: str) -> str:
    """A run's row name without the table's bold."""
    return ROW_NAME[lab].strip("*")
MC_RUNS = ("paper/default", "fixed-order-3/default", "fixed-order-3/noise <= three loops", "fixed-order-3/relaxed",
           "fixed-order-3/relaxed, no robust rows", "fixed-order-3/default, identified model")
DENSE_RUNS = ("paper/default", "fixed-order-3/default")
# CLI wall targets [s]: the tuner's speed target, and the README's benchmark table's (with every default goal)
CLI_TARGETS_S = {"speed target": 1.5, "README": 2.0}



def cli_wall(n: int = 3, extra: tuple[str, ...] = (), docs: list | None = None) -> list[float]:
    """Wall times [s] of ``n`` CLI runs, after one untimed run (the first run after the other
    benchmarks reads the interpreter's and the libraries' files back from disk); their
    design.json documents appended to ``docs``."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(n + 1):
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "dualdob", "tune", "--band", "1-20Hz", "-o", f"{d}/design.json",
                                *extra], capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(r.stderr)
            if i == 0:
                continue
            out.append(time.perf_counter() - t)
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


def _platform_4k_200(platform):
    """The reference platform at 4 kHz fast loops and a 200 Hz CCD (latency 1 frame), as tests/test_tune.py."""
    from dualdob.platform import Rates

    return platform.with_changes(rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=1))


def exchange_cases(platform) -> list[tuple[str, object, TuneSpec]]:
    """The exchange-loop table's cases: the reference (``dualdob tune --band 1-20Hz``), the jitter
    objective with the bundled PSD and the 4 kHz / 200 Hz platform, each with the defaults, with
    ``--firmware-format cmsis-f32`` and with ``--family paper``, and two specifications whose
    designs exceeded bounds between the points before the loop (relaxed, order 5)."""
    from dualdob.psdfile import example_psd_path, read_psd

    psd = read_psd(str(example_psd_path()))
    p4 = _platform_4k_200(platform)
    out = []
    for opt, kw in (("defaults", {}), ("`--firmware-format cmsis-f32`", {"firmware_format": "cmsis-f32"}),
                    ("`--family paper`", {"family": "paper"})):
        out += [(f"reference, {opt}", platform, TuneSpec(**kw)),
                (f"jitter objective, {opt}", platform, TuneSpec(objective="jitter", disturbance_psd=psd, **kw)),
                (f"4 kHz / 200 Hz, {opt}", p4, TuneSpec(**kw))]
    out += [("reference, relaxed", platform, TuneSpec(**RELAXED)),
            ("reference, `--order 5`", platform, TuneSpec(order=5))]
    return out


def exchange_table(platform) -> list[dict]:
    """Per case of :func:`exchange_cases`: the exchange loop's rounds, the points it added, the
    worst row of the dense check (20 000 points) before and after it, and the cost it took."""
    rows = []
    for name, p, spec in exchange_cases(platform):
        t = time.perf_counter()
        run = tune_compensators(p, spec, options=RunOptions(starts=4))
        dt = time.perf_counter() - t
        x = run.result.exchange
        r = run.result
        dc = dense_check(run.ctx, r.theta, r.x, r.y)
        rows.append({"case": name, "rounds": x.rounds, "points": len(x.points_hz), "before": x.before.to_dict(),
                     "after": x.after.to_dict(), "exceeded_after": dc["exceeded"], "cost_change_db": x.cost_after_db
                     - x.cost_before_db, "objective": spec.objective, "time_s": dt, "stopped": x.stopped})
        print(f"exchange: {name:45s} {x.rounds} round(s), {len(x.points_hz)} point(s); worst before "
              f"{x.before.describe()} (excess {x.before.excess:+.2g}), after {x.after.describe()} (excess "
              f"{x.after.excess:+.2g}); cost {x.cost_after_db - x.cost_before_db:+.3g} dB; {dt:.2f} s", flush=True)
    return rows


def exchange_md(rows: list[dict], record: str) -> str:
    """The docs/tuning.md block of :func:`exchange_table`."""
    def worst(d: dict) -> str:
        u = " dB" if d["unit"] == "dB" else ""
        ex = f"{d['excess']:+.2g}" + (" dB" if d["unit"] == "dB" else " of the limit")
        return f"{d['constraint']} {d['value']:.5g}{u} at {d['freq_hz']:.4g} Hz ({ex})".replace("|", "\\|")
    lines = [record, "", "Worst: the row furthest beyond its limit, or closest to it, over every imposed row (its excess in "
             "the tolerance's unit: dB, or a fraction of the limit). Cost change: the objective (the band average, or "
             "the jitter in dB) after the loop minus before.", "",
             "| case | rounds | points added | worst before the loop (excess) | worst after | cost change "
             "[dB] | in-process time |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['rounds']} | {r['points']} | {worst(r['before'])} | {worst(r['after'])} | "
                     f"{r['cost_change_db']:+.3g}{' (jitter)' if r['objective'] == 'jitter' else ''} | "
                     f"{r['time_s']:.2f} s |")
    n_bad = sum(1 for r in rows if r["before"]["excess"] > 1e-3)
    lines += ["", f"{n_bad} of {len(rows)} cases exceeded a bound by more than the tolerance before the loop; after it "
              f"{sum(1 for r in rows if r['exceeded_after'])} do (the dense check's `exceeded`); most rounds: "
              f"{max(r['rounds'] for r in rows)}."]
    return "\n".join(lines)


#: Runs of each tuner per model in the baseline comparison (after one untimed run of each).
BASELINE_RUNS = 3


def baseline_checkout(ref: str, d: str) -> tuple[str, str]:
    """``git archive`` of commit ``ref`` of this repository unpacked into ``d``: ``(d, short hash)``."""
    root = Path(__file__).resolve().parents[1]
    rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", ref], capture_output=True, text=True)
    if rev.returncode != 0:
        raise SystemExit(f"bench_tune: --baseline {ref}: not a commit of {root} ({rev.stderr.strip()}); give a "
                         "commit, tag or branch, e.g. --baseline da834ec")
    arc = subprocess.run(["git", "-C", str(root), "archive", "--format=tar", ref], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", d], input=arc.stdout, check=True)
    return d, rev.stdout.strip()


def _children_cpu() -> float:
    """User + system CPU time [s] of this process's finished children."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


#: The ablation of the region's speed changes: (label, stages, depth backoff [dB] or None for the default).
REGION_ABLATION = (("nominal pass first, depth backoff (the default)", Stages(), None),
                   ("every row from the start, depth backoff", Stages(nominal_first=False), None),
                   ("nominal pass first, no depth backoff", Stages(), 0.0),
                   ("every row from the start, no depth backoff (the code before)", Stages(nominal_first=False), 0.0))


def _deepest_db(platform, design, plant, n: int = 4000) -> float:
    """The lowest 20 log10 |E_dual/E_0| [dB] on ``n`` log points of 1-20 Hz with ``plant`` as Ga."""
    b = LoopBlocks.from_platform(platform, design).with_(Ga=plant)
    r = loop_response(b, hz_to_rad(np.geomspace(1, 20, n)))
    return float(np.min(20 * np.log10(np.abs(r.Edual / r.E0))))


def region_ablation(model: str, n: int = BASELINE_RUNS) -> list[dict]:
    """Per :data:`REGION_ABLATION` case: the in-process time of the tune on the identified
    ``model`` (min of ``n``), its band average and worst in band on the model and on the true
    plant, the deepest point between the band's points on the model, and the promise table's
    region cells (smallest share over the rows, and the time of :func:`region_rows`)."""
    platform = load_platform()
    default = tuning_problem.DEPTH_BACKOFF_DB
    out = []
    for label, stages, back in REGION_ABLATION:
        tuning_problem.DEPTH_BACKOFF_DB = default if back is None else back
        try:
            ts = []
            for _ in range(n):
                t = time.perf_counter()
                run = tune_compensators(platform, TuneSpec(), model, RunOptions(stages=stages))
                ts.append(time.perf_counter() - t)
        finally:
            tuning_problem.DEPTH_BACKOFF_DB = default
        r, ev = run.result, run.result.evaluation
        t = time.perf_counter()
        reg = region_rows(run.ctx, r.theta, r.x, r.y, tol=1e-3)
        t_reg = time.perf_counter() - t
        tp = on_true_plant(platform, r.design)
        out.append({"case": label, "time_s": min(ts), "band_average_db": ev.cost_db, "worst_inband_db": ev.worst_inband_db,
                    "true_band_average_db": tp["band_average_db"], "true_worst_inband_db": tp["worst_inband_db"],
                    "deepest_db": _deepest_db(platform, r.design, run.inputs.platform.Ga_model),
                    "min_region_share": min(v["share"] for v in reg.values()), "region_rows_s": t_reg})
        print(f"ablation: {label:62s} {min(ts):.2f} s | avg {ev.cost_db:+.3f} dB, worst {ev.worst_inband_db:+.2f} dB | "
              f"true plant {tp['band_average_db']:+.3f} / {tp['worst_inband_db']:+.2f} dB | deepest "
              f"{out[-1]['deepest_db']:+.4f} dB | region share >= {out[-1]['min_region_share']:.3f} "
              f"(region_rows {t_reg:.2f} s)", flush=True)
    return out


def baseline_speed(ref: str, n: int = BASELINE_RUNS) -> dict:
    """CLI wall [s] of ``dualdob tune --band 1-20Hz`` of this checkout and of commit ``ref``
    (:func:`baseline_checkout` on ``PYTHONPATH``, the same interpreter and libraries), on the
    platform's models and on the same identified model.json (with its covariance: the
    confidence region), alternated run by run so that both see the same load: min of ``n``
    each after one untimed run of each, and their ratio per model."""
    this = str(Path(__file__).resolve().parents[1])
    out: dict = {"baseline": ref, "runs": n, "models": {}}
    with tempfile.TemporaryDirectory() as d:     # cwd outside both trees: each imports its own dualdob
        old, out["baseline_commit"] = baseline_checkout(ref, tempfile.mkdtemp(dir=d))
        trees = {"this checkout": this, "baseline": old}
        models = {"platform models": "platform", "identified model": identified_model(d)}
        for lab, mdl in models.items():
            walls: dict[str, list[float]] = {k: [] for k in trees}
            cpus: dict[str, list[float]] = {k: [] for k in trees}
            band: dict[str, float] = {}
            for i in range(n + 1):
                for k, tree in trees.items():
                    dst = f"{d}/{k.replace(' ', '_')}.json"
                    t, c = time.perf_counter(), _children_cpu()
                    r = subprocess.run([sys.executable, "-m", "dualdob", "tune", "--band", "1-20Hz", "--model", mdl,
                                        "-o", dst], capture_output=True, text=True, cwd=d,
                                       env={**os.environ, "PYTHONPATH": tree})
                    if r.returncode != 0:
                        raise RuntimeError(f"{k}: {r.stderr}")
                    if i:
                        walls[k].append(time.perf_counter() - t)
                        cpus[k].append(_children_cpu() - c)
                    band[k] = json.loads(Path(dst).read_text())["objective"]["band_average_db"]
            out["models"][lab] = {"walls_s": walls, "cpu_s": cpus, "band_average_db": band,
                                  "ratio": min(walls["this checkout"]) / min(walls["baseline"]),
                                  "cpu_ratio": min(cpus["this checkout"]) / min(cpus["baseline"])}
        out["ablation"] = region_ablation(models["identified model"])
    with open("/proc/loadavg") as fh:
        out["loadavg"] = " ".join(fh.read().split()[:3])
    return out


def baseline_lines(bs: dict) -> list[str]:
    """What :func:`baseline_speed` prints: one line per model."""
    out = []
    for lab, m in bs["models"].items():
        w, b = m["walls_s"], m["band_average_db"]
        out.append(f"dualdob tune --band 1-20Hz ({lab}), alternated with commit {bs['baseline_commit']}: this checkout "
                   f"{min(w['this checkout']):.2f} s ({', '.join(f'{v:.2f}' for v in w['this checkout'])}), baseline "
                   f"{min(w['baseline']):.2f} s ({', '.join(f'{v:.2f}' for v in w['baseline'])}), min of {bs['runs']} "
                   f"each: ratio {m['ratio']:.3f} (target <= 1.5); band average {b['this checkout']:+.3f} dB "
                   f"(baseline {b['baseline']:+.3f} dB)")
    for lab, m in bs["models"].items():
        c = m["cpu_s"]
        out.append(f"CPU time ({lab}): this checkout {min(c['this checkout']):.2f} s, baseline {min(c['baseline']):.2f} s "
                   f"(min of {bs['runs']} each): ratio {m['cpu_ratio']:.3f}")
    out.append(f"load average at the end {bs['loadavg']}")
    return out


def baseline_md(bs: dict) -> str:
    """The ``region-speed`` block of docs/tuning.md."""
    rows = ["| model | this checkout | commit " + bs["baseline_commit"] + " | ratio (target <= 1.5) | band average |",
            "|---|---|---|---|---|"]
    for lab, m in bs["models"].items():
        w, b = m["walls_s"], m["band_average_db"]
        rows.append(f"| {lab} | {min(w['this checkout']):.2f} s | {min(w['baseline']):.2f} s | {m['ratio']:.3f} | "
                    f"{b['this checkout']:+.3f} dB (baseline {b['baseline']:+.3f} dB) |")
    abl = ["| identified model | in-process time | band average (model) | worst in band (model) | band average / worst "
           "(true plant) | deepest point, 4000 band points | region promises: smallest share |",
           "|---|---|---|---|---|---|---|"]
    for a in bs["ablation"]:
        abl.append(f"| {a['case']} | {a['time_s']:.2f} s | {a['band_average_db']:+.3f} dB | {a['worst_inband_db']:+.2f} dB | "
                   f"{a['true_band_average_db']:+.3f} / {a['true_worst_inband_db']:+.2f} dB | {a['deepest_db']:+.4f} dB | "
                   f"{a['min_region_share']:.3f} |")
    return "\n".join([
        f"Measured by `bench/bench_tune.py --baseline {bs['baseline']} --docs docs/tuning.md` on {machine()}, "
        f"{time.strftime('%Y-%m-%d')}, load average {bs['loadavg']} at the end (a machine shared with other jobs): "
        f"`dualdob tune --band 1-20Hz` CLI wall (interpreter and imports included), this checkout and commit "
        f"{bs['baseline_commit']} (before the exchange loop, the promise table and the confidence region; a `git "
        f"archive` of it on `PYTHONPATH`, the same interpreter and libraries) alternated run by run on the same "
        f"model.json (`dualdob simulate sweep` + `dualdob identify`, with its covariance), min of {bs['runs']} each.",
        "", *rows, "", "CPU time of the same runs (user + system, less sensitive to the other jobs): "
        + ", ".join(f"{lab} {min(m['cpu_s']['this checkout']):.2f} s vs {min(m['cpu_s']['baseline']):.2f} s (ratio "
                    f"{m['cpu_ratio']:.3f})" for lab, m in bs["models"].items()) + ".",
        "", f"Ablation on the same model.json, in-process (imports excluded), min of {bs['runs']} runs each; the promise "
        "table's region cells on 200 drawn plants at the dense check's tolerance (1e-3):", "", *abl])


#: Packages whose import time is reported apart (first matching prefix wins).
IMPORT_GROUPS = (
    ("scipy.stats (imported by scipy.signal)", ("scipy.stats",)),
    ("scipy.signal", ("scipy.signal",)),
    ("scipy, the rest", ("scipy",)),
    ("cvxpy and its solver packages", ("cvxpy", "osqp", "jinja2", "markupsafe", "highspy", "scs", "clarabel", "ecos")),
    ("numpy", ("numpy",)),
    ("dualdob", ("dualdob",)),
)


def import_shares(n: int = 3) -> dict:
    """Where the CLI's wall time goes: the bare interpreter (``python -c pass``, min of ``n``)
    and the self time of every module ``dualdob tune --band 1-20Hz --model platform`` imports
    (``python -X importtime``, min over ``n`` runs of each group's sum), grouped by package."""
    def wall(cmd: list[str]) -> float:
        t = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        return time.perf_counter() - t

    bare = min(wall([sys.executable, "-c", "pass"]) for _ in range(n))
    groups: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(n):
            r = subprocess.run([sys.executable, "-X", "importtime", "-m", "dualdob", "tune", "--band", "1-20Hz",
                                "--model", "platform", "-o", f"{d}/design.json"], capture_output=True, text=True)
            got: dict[str, float] = {}
            for line in r.stderr.splitlines():
                parts = line.split("|")
                if not line.startswith("import time:") or len(parts) != 3 or not parts[0].split(":")[1].strip().isdigit():
                    continue
                name = parts[2].strip()
                g = next((lab for lab, pre in IMPORT_GROUPS if any(name == q or name.startswith(q + ".") for q in pre)),
                         "other")
                got[g] = got.get(g, 0.0) + int(parts[0].split(":")[1]) * 1e-6
            groups = got if not groups else {k: min(v, groups.get(k, v)) for k, v in got.items()}
    return {"interpreter_s": bare, "imports_s": sum(groups.values()), "import_groups_s": groups}


def scipy_baselines(platform, spec: TuneSpec, seed: int = 0) -> dict:
    from scipy.optimize import differential_evolution, minimize

    run = tune_compensators(platform, spec, options=RunOptions(budget_s=0.05))  # only for the context (grids)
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

    from dualdob.tuning.run import context_for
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


def paper_rows(run) -> dict:
    """The paper's design's values of the goal rows under ``run``'s specification (as
    ``paper_metrics`` evaluates it): ``{name: {value, limit, margin, freq_hz, ...}}``."""
    pf = PaperFamily(run.ctx.family.ga_model)
    d = run.inputs.platform.design("paper")
    return evaluate(run.ctx.with_family(pf), *pf.from_paper(d.Cfa, d.Cfp)).values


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
    n_unstable, n_unstable_c, n_disagree, imps = 0, 0, 0, []
    t = time.perf_counter()
    for _ in range(n):
        Ka = f0["Ka"] * rng.uniform(0.8, 1.2)
        wn = f0["wn"] * rng.uniform(0.9, 1.1)
        xi = f0["xi"] * rng.uniform(0.7, 1.3)
        lat = platform.rates.ccd_latency_frames + int(rng.integers(-1, 2))
        p2 = platform.with_changes(Ga=ga_rational(Ka, wn, xi, f0["Ta"]), rates=replace(platform.rates, ccd_latency_frames=lat))
        ok, det = check_stability(p2, design)
        n_unstable += (not ok)
        n_unstable_c += (not det["continuous"]["stable"])
        n_disagree += (ok != det["continuous"]["stable"])
        r = loop_response(LoopBlocks.from_platform(p2, design), w)
        imps.append(float(np.mean(20 * np.log10(np.abs(r.Edual / r.E0)))))
    return {"samples": n, "unstable": n_unstable, "unstable_continuous": n_unstable_c, "verdicts_differ": n_disagree,
            "worst_band_average_db": max(imps), "mean_band_average_db": float(np.mean(imps)),
            "best_band_average_db": min(imps), "time_s": time.perf_counter() - t}



def cross_check(platform, design) -> dict:
    """``dualdob verify`` of ``design`` (noise off, and noise on with the same seed) beside the
    predicted rejection 20log10|E_dual/E_0| at the same frequencies [dB]."""
    f = list(VERIFY["freqs_hz"])
    kw = {k: v for k, v in VERIFY.items() if k != "freqs_hz"}
    quiet = verify(platform, design, f, noise=False, **kw)
    noisy = verify(platform, design, f, noise=True, **kw)
    r = loop_response(LoopBlocks.from_platform(platform, design), hz_to_rad(np.array(f)))
    return {"freq_hz": f, "simulated_db": [float(20 * np.log10(x.rms["dual_dob"] / x.rms["no_dob"])) for x in quiet.rows],
            "predicted_db": [float(v) for v in 20 * np.log10(np.abs(r.Edual / r.E0))],
            "noisy_dual_rms_urad": [x.rms["dual_dob"] * 1e6 for x in noisy.rows],
            "predicted_noise_urad": predicted_noise(platform, design)["tuned"]["rms_urad"]}


def md_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def spec_text(d: dict) -> str:
    names = {"max_inband_excess_db": "in-band excess {} dB", "acc_dob_limit": "`|1 - Ga~ Cfa|` <= {}"}
    return ", ".join(names[k].format(f"{v:g}") for k, v in d.items())


def figures_md(out: dict, record: str) -> dict[str, str]:
    """The ``figures-*`` blocks of docs/tuning.md from one full run's ``out`` (``record``: the
    machine and command line)."""
    R = out
    d, p, fo = R["fixed-order-3/default"], R["paper/default"], "fixed-order-3/default"
    pid, fid = R["paper/default, identified model"], R["fixed-order-3/default, identified model"]
    blocks = {}
    pr = R["paper_rows"]
    depth, att, free = pr["inband_depth"], pr["acc_dob_attainable"], pr["acc_dob_unattainable"]
    blocks["figures-paper"] = (
        f"The paper's design on the reference (generated by `bench/bench_tune.py --docs docs/tuning.md`): deepest "
        f"in-band value {-depth['value']:+.1f} dB at {depth['freq_hz']:.2f} Hz (depth floor {depth['limit']:g} dB: "
        f"{'inside' if depth['margin'] >= 0 else 'outside'}); `|1 - Ga~ Cfa|` {free['value']:.2f} at "
        f"{free['freq_hz']:.2f} Hz where it is not enforced, and {att['value']:.2f} at {att['freq_hz']:.2f} Hz in the "
        f"enforced region (limit {att['limit']:g}: {'met' if att['margin'] >= 0 else 'violated'}).")
    blocks["figures-intro"] = (
        f"On the reference platform (figures generated by `bench/bench_tune.py --docs docs/tuning.md`, "
        f"section Figures): J = {d['band_average_db']:+.2f} dB for the default family, "
        f"{p['band_average_db']:+.2f} dB for the paper family and {p['paper_band_average_db']:+.2f} dB for the "
        f"paper's own design; on an identified model {fid['band_average_db']:+.2f}, {pid['band_average_db']:+.2f} "
        f"and {pid['paper_band_average_db']:+.2f} dB.")

    def row(lab):
        v = R[lab]
        paper = f"{v['paper_band_average_db']:+.2f}, {'feasible' if v['paper_feasible'] else 'infeasible'}"
        return [ROW_NAME[lab], f"{v['band_average_db']:+.2f}", f"{v['worst_inband_db']:+.2f}", paper,
                f"{v['gain_over_paper_db']:+.2f}", f"{v['noise']['increase_db']:+.2f}", f"{v['time_s']:.2f} s"]

    tight = R["paper/relaxed-tight"]
    bounds = "; ".join(f"{prose_name(lab)}: " + (", ".join(f"`{b['coord']}` at its {b['bound']} bound {b['value']:g}"
                                                        for b in R[lab]["at_bounds"]) or "none")
                       for lab in (fo, "fixed-order-3/default, --coef-bound 100"))
    fr, ft = R["fixed-order-3/relaxed"], R["fixed-order-3/relaxed-tight"]
    tps = [(prose_name(lab), R[lab]) for lab in ("paper/default, identified model", "fixed-order-3/default, identified model")]
    blocks["figures-runs"] = "\n\n".join([
        record,
        f"The paper's design scores J = {p['paper_band_average_db']:+.2f} dB (platform models) and "
        f"{pid['paper_band_average_db']:+.2f} dB (identified model), worst in band "
        f"{p['paper_worst_inband_db']:+.2f} dB at {p['paper_worst_inband_freq_hz']:.2f} Hz. Under the default "
        f"specification it violates: {', '.join(p['paper_violated']) or 'nothing'}. \"Relaxed\": "
        f"{spec_text(RELAXED)}. \"Relaxed just enough\": {spec_text(RELAXED_TIGHT)}; under it the paper's design "
        f"violates: {', '.join(tight['paper_violated']) or 'nothing (feasible)'}.",
        md_table(["run", "J [dB]", "worst in band [dB]", "paper's design under the same spec", "gain [dB]", "noise [dB]",
                  "in-process time"], [row(lab) for lab, *_ in RUNS]),
        "The designs tuned on the identified model, judged on the true reference plant: " + "; ".join(
            f"{n}: J {v['true_plant']['band_average_db']:+.2f} dB (on the model {v['band_average_db']:+.2f}), worst "
            f"{v['true_plant']['worst_inband_db']:+.2f} dB, multi-rate {'stable' if v['true_plant']['stable'] else 'UNSTABLE'}"
            f" (spectral radius {v['true_plant']['spectral_radius']:.4f})" for n, v in tps) + ".",
        f"Fixed-order N=3: relaxed {fr['band_average_db']:+.2f} dB, relaxed just enough {ft['band_average_db']:+.2f} dB, "
        f"defaults {d['band_average_db']:+.2f} dB "
        f"(relaxed minus defaults: {fr['band_average_db'] - d['band_average_db']:+.2f} dB). Coordinates on their "
        f"search box: {bounds}.",
    ])

    sa = R["scipy/SLSQP alone, fixed-order-3/default"]
    bf = R["brute_force/paper/default"]
    sc = {k: R[f"scipy/{k}"] for k in ("default", "relaxed")}

    def cell(v, n=None):
        return f"{v['band_average_db'] if 'band_average_db' in v else v['cost_db']:+.2f} dB, {v['time_s']:.2f} s" + \
            (f" ({v['nfev']} evaluations{'' if v['feasible'] else ', infeasible'})" if n else "")
    blocks["figures-brute"] = (
        f"Best on the grid: {bf:+.3f} dB; the tuner: {p['band_average_db']:+.3f} dB "
        f"({bf - p['band_average_db']:+.3f} dB in the tuner's favour).")
    blocks["figures-scipy"] = "\n\n".join([
        md_table(["method", "defaults: J, time", "relaxed: J, time"], [
            ["`dualdob tune --family paper`", cell(p), cell(R["paper/relaxed"])],
            ["`dualdob tune` (fixed-order, the default)", cell(d), cell(fr)],
            ["scipy SLSQP", cell(sc["default"]["SLSQP"], 1), cell(sc["relaxed"]["SLSQP"], 1)],
            ["scipy differential_evolution", cell(sc["default"]["differential_evolution"], 1),
             cell(sc["relaxed"]["differential_evolution"], 1)]]),
        f"scipy SLSQP alone on the whole default problem ({sa['rows']} goal rows, exact gradients, from the paper's "
        f"design, no screening, working set or multi-start): {sa['cost_db']:+.2f} dB "
        f"({'feasible' if sa['feasible'] else 'infeasible'}), {sa['time_s']:.2f} s in-process, {sa['nit']} iterations "
        f"(\"{sa['message']}\"); `dualdob tune`: {d['band_average_db']:+.2f} dB.",
    ])

    mcs = {lab: R[f"monte_carlo/{lab}"] for lab in MC_RUNS}
    n = mcs[fo]["samples"]
    differ = sum(m["verdicts_differ"] for m in mcs.values())
    blocks["figures-mc"] = "\n\n".join([
        f"{n} plants per design, seed 1. The multi-rate and the continuous verdicts differ on {differ} of the "
        f"{n * len(mcs)} (design, plant) pairs.",
        md_table(["design", "unstable (multi-rate / continuous)", "worst / mean / best J [dB]"], [
            [ROW_NAME[lab], f"{m['unstable']} / {m['unstable_continuous']}",
             f"{m['worst_band_average_db']:+.2f} / {m['mean_band_average_db']:+.2f} / {m['best_band_average_db']:+.2f}"]
            for lab, m in mcs.items()]),
    ])

    # every min-of-3 measurement of the run: the machine's run-to-run spread is of the order of the
    # margin to the target, so one verdict from one of them would say more than the run does
    walls = {"platform models, first set": min(R["certificate"]["cli_wall_s/cone"]),
             "platform models, second set": min(R["cli_wall_s/platform models"]),
             "identified model": min(R["cli_wall_s/identified model"])}
    targets = "; ".join(f"<= {t:g} s ({k}): met by {sum(w <= t for w in walls.values())} of {len(walls)}"
                        for k, t in CLI_TARGETS_S.items())
    blocks["figures-cli"] = (
        "`dualdob tune --band 1-20Hz` CLI wall, min of 3 after one untimed run, three sets in this run: "
        + ", ".join(f"{w:.2f} s ({k})" for k, w in walls.items())
        + f"; the tuning itself takes {d['time_s']:.2f} s in-process (table above). Targets: {targets}.")

    cc = R["cross_check"]
    blocks["figures-sim"] = "\n\n".join([
        md_table(["f [Hz]", *[f"{f:g}" for f in cc["tuned"]["freq_hz"]]], [
            [lab, *[f"{v:+.2f}" for v in cc[k][key]]]
            for lab, k, key in (("tuned, simulated [dB]", "tuned", "simulated_db"),
                                ("tuned, predicted [dB]", "tuned", "predicted_db"),
                                ("paper's design, simulated [dB]", "paper", "simulated_db"),
                                ("paper's design, predicted [dB]", "paper", "predicted_db"))]),
        "With noise on (same seed), the Dual-DOB residual of the tuned design is "
        f"{min(cc['tuned']['noisy_dual_rms_urad']):.1f}-{max(cc['tuned']['noisy_dual_rms_urad']):.1f} urad RMS over "
        f"these frequencies; the predicted white-noise LOS RMS (`predicted_noise`) is "
        f"{cc['tuned']['predicted_noise_urad']:.1f} urad.",
    ])

    ta = [(lab, R[lab]) for lab in ("fixed-order-3/relaxed-tight", "fixed-order-3/relaxed", "paper/relaxed-tight",
                                    "paper/relaxed")]
    b_ok = [(prose_name(lab), R[lab]["gain_over_paper_db"]) for lab in
            ("paper/default", fo, "paper/default, identified model", "fixed-order-3/default, identified model")]
    robust = [m for lab, m in mcs.items() if "no robust" not in lab]
    free = mcs["fixed-order-3/relaxed, no robust rows"]
    blocks["figures-targets"] = "\n".join([
        "* (a) +3 dB over the paper's design with the constraints relaxed until it is feasible: " + "; ".join(
            f"{prose_name(lab)}: gain {v['gain_over_paper_db']:+.2f} dB ({met(v['gain_over_paper_db'] >= 3.0)}; the "
            f"paper's design is {'feasible' if v['paper_feasible'] else 'infeasible'} under this spec)" for lab, v in ta)
        + f". scipy on the paper family, relaxed: SLSQP {sc['relaxed']['SLSQP']['cost_db']:+.2f} dB, differential "
        f"evolution {sc['relaxed']['differential_evolution']['cost_db']:+.2f} dB.",
        "* (b) better than the paper's design under the default constraints: " + "; ".join(
            f"{n}: gain {g:+.2f} dB ({met(g > 0)})" for n, g in b_ok) + ".",
        f"* (c) the tuner against the dense brute force of the paper family: {bf - p['band_average_db']:+.3f} dB in "
        f"the tuner's favour ({met(p['band_average_db'] <= bf)}).",
        f"* (d) Monte Carlo: {sum(m['unstable'] for m in robust)} unstable of {n * len(robust)} (design, plant) pairs "
        f"for the designs with the robust-set rows ({met(all(m['unstable'] == 0 for m in robust))}); without them "
        f"{free['unstable']} / {free['samples']}.",
        "* Speed: CLI wall " + ", ".join(f"{w:.2f} s" for w in walls.values()) + f" (min of 3 each); {targets}.",
    ])

    dense = "; ".join(
        f"{prose_name(lab)}: smallest margin {v['margin']:+.2g} ({v['name']}"
        + ("" if v["freq_hz"] is None else f", {v['freq_hz']:.2f} Hz") + "), "
        f"exceeded beyond the tolerance: {', '.join(v['exceeded']) or 'none'}"
        for lab, v in ((lab, R[lab]["dense"]) for lab in DENSE_RUNS))
    e8 = R["fixed-order-3/default, 8 starts"]
    blocks["figures-limits"] = (
        f"In the same run: fixed-order N=3 with 4 starts {d['band_average_db']:+.2f} dB, with 8 starts "
        f"{e8['band_average_db']:+.2f} dB; relaxed {fr['band_average_db']:+.2f} dB against relaxed just enough "
        f"{ft['band_average_db']:+.2f} dB. Dense check on 20 000 points: {dense}.")
    return blocks


def write_blocks(path: str, blocks: dict[str, str]) -> None:
    """Replace the text between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` of ``path`` for
    every ``NAME`` of ``blocks`` (each pair must be there once)."""
    doc = Path(path).read_text()
    for name, md in blocks.items():
        b, e = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
        if doc.count(b) != 1 or doc.count(e) != 1:
            raise ValueError(f"{path}: expected one {b} ... {e} pair")
        i, j = doc.index(b) + len(b), doc.index(e)
        doc = doc[:i] + "\n" + md + "\n" + doc[j:]
    Path(path).write_text(doc)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", type=int, default=200)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="only the CLI wall times and the SLSQP-alone baseline")
    ap.add_argument("--docs", default=None, help="write the figures between the <!-- NAME:begin --> and <!-- NAME:end "
                    "--> markers of this file (docs/tuning.md): the certificate block, and without --quick the "
                    "figures-* blocks")
    ap.add_argument("--baseline", default=None, metavar="REF", help="only the speed ratio: time the CLI of this "
                    "checkout alternated with commit REF of this repository (a git archive of it on PYTHONPATH), on the "
                    "platform's models and on an identified model.json; the record goes to "
                    "bench/results/bench_tune_baseline.txt and, with --docs, into its region-speed block")
    ap.add_argument("--render", default=None, metavar="JSON", help="only write the figures-* blocks of --docs from the "
                    "--json file of an earlier full run (no run)")
    a = ap.parse_args()
    if a.render:
        out = json.loads(Path(a.render).read_text())
        write_blocks(a.docs, figures_md(out, out["record"]))
        if "exchange" in out:
            write_blocks(a.docs, {"exchange": exchange_md(out["exchange"], out.get("exchange_record", out["record"]))})
        return
    if a.baseline:
        bs = baseline_speed(a.baseline)
        lines = baseline_lines(bs)
        print("\n".join(lines))
        res = Path(__file__).resolve().parent / "results"
        (res / "bench_tune_baseline.txt").write_text(f"machine: {machine()}; {time.strftime('%Y-%m-%d')}\n"
                                                     + "\n".join(lines) + "\n")
        if a.json:
            Path(a.json).write_text(json.dumps(bs, indent=2, default=float))
        if a.docs:
            write_blocks(a.docs, {"region-speed": baseline_md(bs)})
        return
    t_start = time.perf_counter()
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
    imp = import_shares()
    out["cli_import_shares"] = imp
    print(f"of which (separate runs): interpreter {imp['interpreter_s']:.2f} s, imports {imp['imports_s']:.2f} s "
          "(self times under python -X importtime: "
          + ", ".join(f"{k} {v:.2f} s" for k, v in sorted(imp["import_groups_s"].items(), key=lambda kv: -kv[1]))
          + f"); the rest, {min(walls) - imp['interpreter_s'] - imp['imports_s']:.2f} s, is the command's own work")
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
        write_blocks(a.docs, {"certificate": md})
    ex_rows = exchange_table(platform)
    out["exchange"] = ex_rows
    out["exchange_record"] = ex_record = (f"Generated by `bench/bench_tune.py {'--quick ' if a.quick else ''}--docs docs/tuning.md` on "
                 f"{machine()}, {time.strftime('%Y-%m-%d')}; every run 4 starts.")
    if a.docs:
        write_blocks(a.docs, {"exchange": exchange_md(ex_rows, ex_record)})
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
    for label, _, spec, starts, identified in RUNS:
        mdl = model if identified else None
        t = time.perf_counter()
        run = tune_compensators(platform, spec, mdl, options=RunOptions(starts=starts))
        dt = time.perf_counter() - t
        pm = paper_metrics(run, platform)
        ev = run.result.evaluation
        designs[label] = run.result.design
        runs[label] = run
        out[label] = {"band_average_db": ev.cost_db, "worst_inband_db": ev.worst_inband_db, "time_s": dt,
                      "paper_band_average_db": pm["band_average_db"], "paper_feasible": pm["feasible_under_spec"],
                      "gain_over_paper_db": pm["band_average_db"] - ev.cost_db, "refinements": run.result.outer_evaluations,
                      "status": run.result.inner.status, "mm_iterations": run.result.inner.iterations,
                      "paper_worst_inband_db": pm["worst_inband_db"], "paper_worst_inband_freq_hz": pm["worst_inband_freq_hz"],
                      "paper_violated": pm["violated"],
                      "first_order_ok": run.result.kkt["first_order_ok"], "active": [x["constraint"] for x in run.result.active],
                      "at_bounds": run.result.kkt["at_bounds"],
                      "noise": predicted_noise(run.inputs.platform, run.result.design)}
        if label == "paper/default":
            out["paper_rows"] = paper_rows(run)
        if label in DENSE_RUNS:
            r = run.result
            dc = dense_check(run.ctx, r.theta, r.x, r.y)
            name, v = min(((k, v) for k, v in dc["values"].items()
                           if v.get("margin") is not None and np.isfinite(v["margin"])), key=lambda kv: kv[1]["margin"])
            f = v.get("freq_hz")
            out[label]["dense"] = {"name": name, "margin": v["margin"], "exceeded": dc["exceeded"],
                                   "freq_hz": float(np.ravel(f)[0]) if f is not None and np.size(f) else None}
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
    for label in MC_RUNS:
        mc = monte_carlo(platform, designs[label], a.mc)
        out[f"monte_carlo/{label}"] = mc
        print(f"Monte Carlo {label:40s}: {mc['samples']} plants, {mc['unstable']} unstable (multi-rate), "
              f"{mc['unstable_continuous']} (continuous), worst band average "
              f"{mc['worst_band_average_db']:+.2f} dB (mean {mc['mean_band_average_db']:+.2f}, best {mc['best_band_average_db']:+.2f})"
              f", {mc['time_s']:.1f} s")
    cc = {"tuned": cross_check(platform, designs["fixed-order-3/default"]),
          "paper": cross_check(platform, platform.design("paper"))}
    out["cross_check"] = cc
    for k, v in cc.items():
        print(f"verify ({k}, noise off): simulated " + ", ".join(f"{f:g} Hz {x:+.2f}" for f, x in zip(v["freq_hz"], v["simulated_db"]))
              + " dB | predicted " + ", ".join(f"{x:+.2f}" for x in v["predicted_db"]) + " dB | noise on: Dual-DOB "
              + ", ".join(f"{x:.1f}" for x in v["noisy_dual_rms_urad"]) + f" urad RMS (predicted {v['predicted_noise_urad']:.1f})")
    out["record"] = (f"Generated by `bench/bench_tune.py --mc {a.mc} --docs docs/tuning.md` on {machine()}, "
                     f"{time.strftime('%Y-%m-%d')}, {time.perf_counter() - t_start:.0f} s wall. Times are of that run.")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2, default=float))
    if a.docs:
        write_blocks(a.docs, figures_md(out, out["record"]))


if __name__ == "__main__":
    main()
