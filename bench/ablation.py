"""Ablation of the tuner's stages: what the returned design loses without each (docs/tuning.md).

Run: ``.venv/bin/python bench/ablation.py [--json out.json] [--docs docs/tuning.md]``.

Each stage switch of :class:`dualdob.tuning.optimize.Stages` is turned off alone, on the
reference platform, the perturbed platform of tests/conftest.py (true plant Ka +10 %, wn -5 %,
xi +20 %) and the reference at 4 kHz / 200 Hz, for the default fixed-order and paper families
(and, for the stages that act only there, a relaxed specification and order 5). The table
gives the band average [dB] with every stage on, the change without each stage (positive:
worse), and the tuner's in-process time. With ``--docs`` the table replaces the block between
the ``<!-- ablation:begin -->`` and ``<!-- ablation:end -->`` markers of that file.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from dualdob.errors import SpecificationError, UnstableDesignError
from dualdob.gaform import ga_rational
from dualdob.platform import Rates, load_platform
from dualdob.tuning import RunOptions, Stages, TuneSpec, tune_compensators

RELAXED = dict(max_inband_excess_db=6.0, acc_dob_limit=1.6)
#: The disk-margin, ACC-only fallback and firmware-realisability goals off: the problem without
#: those rows, where the search runs longest.
GOALS_OFF = dict(min_disk_gm_db=0.0, min_disk_pm_deg=0.0, acc_only_excess_db=float("inf"), firmware_format="none")
#: Column -> stages. "without ...": that stage off; "refine off" lets the cone programs (12 MM
#: iterations) do the refining; "cone programs as a solver": the block-coordinate cone programs
#: after SLSQP, whose step is kept when the exact algebra confirms it (the default takes no step).
ABLATIONS = {
    "without screen": RunOptions(stages=Stages(screen=False)),
    "without SLSQP refine (cone MM instead)": RunOptions(certificate="cone-programs", stages=Stages(refine=False, certify_iter=12)),
    "without lower-order start": RunOptions(stages=Stages(lower_order=False)),
    "SLSQP capped at 60 iterations per start": RunOptions(stages=Stages(refine_iter=60)),
    "working set at 0.15 slack": RunOptions(stages=Stages(working_set_slack=0.15)),
    "cone programs as a solver (may move the point)": RunOptions(certificate="cone-programs"),
    "without stability fall-back": RunOptions(stages=Stages(max_checked=1)),
}



def cases() -> list[tuple[str, object, TuneSpec, tuple[str, ...]]]:
    """``(label, platform, spec, ablations that act there)``."""
    p = load_platform()
    plats = {"reference": p,
             "perturbed": p.with_changes(Ga=ga_rational(3.439 / 1720 * 1.1, 41.5 * 0.95, 0.35 * 1.2, 0.00035)),
             "4 kHz / 200 Hz": p.with_changes(rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=1))}
    common = ("without screen", "without SLSQP refine (cone MM instead)", "SLSQP capped at 60 iterations per start",
              "working set at 0.15 slack", "cone programs as a solver (may move the point)", "without stability fall-back")
    out = []
    for name, plat in plats.items():
        out.append((f"{name}, fixed-order 3", plat, TuneSpec(), common))
        out.append((f"{name}, paper", plat, TuneSpec(family="paper"), common))
    out.append(("reference, fixed-order 3, relaxed", p, TuneSpec(**RELAXED), common))
    out.append(("reference, fixed-order 3, noise <= three loops", p, TuneSpec(max_noise_increase_db=0.0),
                common))
    out.append(("reference, paper, relaxed", p, TuneSpec(family="paper", **RELAXED), common))
    out.append(("reference, fixed-order 3, margin/fallback/firmware goals off", p, TuneSpec(**GOALS_OFF), common))
    for label, spec in (("reference, fixed-order 5", TuneSpec(order=5)),
                        ("reference, fixed-order 5, margin/fallback/firmware goals off", TuneSpec(order=5, **GOALS_OFF))):
        out.append((label, p, spec, ("without lower-order start", "cone programs as a solver (may move the point)")))
    return out


def run_one(platform, spec: TuneSpec, options: RunOptions) -> dict:
    t = time.perf_counter()
    try:
        run = tune_compensators(platform, spec, options=options)
    except (SpecificationError, UnstableDesignError) as exc:
        return {"cost_db": float("nan"), "time_s": time.perf_counter() - t, "error": str(exc)}
    r = run.result
    return {"cost_db": r.evaluation.cost_db, "time_s": time.perf_counter() - t, "stable": r.stability["stable"],
            "refused": sum(len(e.get("candidates", [])) for e in r.search_log
                           if e.get("stage") == "refused by the exact check"),
            "certify_gain_db": r.inner.history_db[0] - r.inner.history_db[-1], "cone_time_s": r.inner.solve_time_s,
            "first_order_ok": r.kkt["first_order_ok"], "status": r.inner.status}


def table(res: dict) -> str:
    names = list(ABLATIONS)
    head = "| case | default [dB] | time [s] | " + " | ".join(names) + " |"
    lines = [head, "|" + "---|" * (3 + len(names))]
    for label, row in res.items():
        base = row["all"]
        cells = []
        for n in names:
            v = row.get(n)
            if v is None:
                cells.append("n/a")
            elif not np.isfinite(v["cost_db"]):
                cells.append("fails")
            else:
                cells.append(f"{v['cost_db'] - base['cost_db']:+.2g} dB, {v['time_s']:.1f} s")
        lines.append(f"| {label} | {base['cost_db']:.3f} | {base['time_s']:.1f} | " + " | ".join(cells) + " |")
    cert = [(label, row[c]["certify_gain_db"], row[c]["cone_time_s"]) for label, row in res.items()
            for c in ("cone programs as a solver (may move the point)",) if c in row and np.isfinite(row[c]["cost_db"])]
    lines.append("")
    lines.append("Cone programs as a solver (cvxpy + Clarabel, one x-block and one y-block program per iteration "
                 "from the refined point): cost they gain over the refined point [dB] and their solve time [s]: "
                 + "; ".join(f"{lab}: {g:.1e} dB, {t:.2f} s" for lab, g, t in cert) + ".")
    lines.append("")
    lines.append("Range over the cases where each switch acts (change of the band average, positive: worse):")
    lines.append("")
    for n in names:
        d = [row[n]["cost_db"] - row["all"]["cost_db"] for row in res.values()
             if n in row and np.isfinite(row[n]["cost_db"])]
        nf = sum(1 for row in res.values() if n in row and not np.isfinite(row[n]["cost_db"]))
        if d:
            lines.append(f"* {n}: {min(d):+.3g} to {max(d):+.3g} dB over {len(d)} cases"
                         + (f", fails in {nf}" if nf else "")
                         + f"; worse by more than 0.01 dB in {sum(x > 0.01 for x in d)}, "
                         f"better by more than 0.01 dB in {sum(x < -0.01 for x in d)}")
    ref = [(label, row["all"]["refused"]) for label, row in res.items()]
    lines.append("Candidates refused as unstable by the check stage (default stages): "
                 + "; ".join(f"{lab}: {n}" for lab, n in ref) + ".")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    ap.add_argument("--docs", default=None)
    a = ap.parse_args()
    res: dict = {}
    run_one(load_platform(), TuneSpec(), RunOptions())   # warm: imports and caches out of the first case's time
    for label, plat, spec, acts in cases():
        row = {"all": run_one(plat, spec, RunOptions())}
        for n in acts:
            row[n] = run_one(plat, spec, ABLATIONS[n])
        res[label] = row
        print(label, json.dumps({k: round(v["cost_db"], 5) for k, v in row.items()}), flush=True)
    md = table(res)
    print(md)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=float))
    if a.docs:
        doc = Path(a.docs).read_text()
        b, e = "<!-- ablation:begin -->", "<!-- ablation:end -->"
        i, j = doc.index(b) + len(b), doc.index(e)
        Path(a.docs).write_text(doc[:i] + "\n" + md + "\n" + doc[j:])



if __name__ == "__main__":
    main()
