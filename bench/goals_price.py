"""The price of each tuning goal (disk margins, ACC-only fallback, firmware), and the jitter budget: writes docs/goals.md.

Run: ``.venv/bin/python bench/goals_price.py [--out docs/goals.md] [--json out.json]``
(~1-2 min: eight tuning runs and the simulated jitter of three designs, 4 seeds each).

On the reference platform with its own models (``--model platform``), band 1-20 Hz:

* the default run (every default goal) and the same run with each new goal dropped in turn
  (disk margins, ACC-only fallback, firmware format) and with all of them dropped (the tuner
  without those rows), each with its band average, disk margins at u / r_a / v, ACC-only worst
  excess, firmware check and jitter budget; also the q31 and q15 firmware formats;
* band-tuned vs jitter-tuned designs (``--objective jitter``) under the bundled spectrum
  (``data/base_rate_flat_1-20Hz.csv``): predicted budget per contribution and the simulated
  line-of-sight RMS (multi-rate loop, random-phase multisine of the PSD + white sensor noise,
  4 seeds, :func:`dualdob.app.jittercheck.verify_jitter`), with the paper's design and three loops;
* which solver stage found each design: the band average after the SLSQP refinement and
  after the cone programs (cvxpy + Clarabel) of the certification.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _run(platform, spec, label, stages=None):  # noqa: ANN001, ANN202
    from dualdob.errors import DualdobInputError
    from dualdob.tuning.api import tune_platform
    from dualdob.tuning.goalsreport import goals_report
    from dualdob.tuning.optimize import Stages

    t0 = time.perf_counter()
    try:
        run = tune_platform(platform, spec, None, max_inner=4, stages=stages or Stages())
    except DualdobInputError as exc:
        return {"label": label, "error": str(exc).splitlines()[0]}
    r = run.result
    gr = goals_report(run.inputs.platform, r.design, spec, r.stability, platform.design("paper"), run.ctx)
    hist = list(r.inner.history_db)
    from dualdob.firmware import check_realisable

    fw = check_realisable(run.inputs.platform, r.design, "f32")
    cm = max(c.error for c in fw.checks if c.realisation.startswith("f32"))
    ref = max(c.error for c in fw.checks if c.realisation == "ref32")
    return {"label": label, "band_average_db": r.evaluation.band_average_db, "minimised_db": r.evaluation.cost_db,
            "worst_inband_db": r.evaluation.worst_inband_db, "theta": r.theta.to_dict(),
            "disk_pm_deg": {p: gr["disk_margins"]["design"][p]["phase_margin_deg"] for p in ("u", "r_a", "v")},
            "disk_gm_db": {p: gr["disk_margins"]["design"][p]["gain_margin_db"] for p in ("u", "r_a", "v")},
            "acc_only_db": gr["fallback"]["acc_only"]["design"]["worst_db"],
            "cfa_off_stable": gr["fallback"].get("cfa_off", {}).get("stable"),
            "firmware_ok": gr["firmware"].get("ok"), "notch_box_hz": gr.get("notch_box_hz"),
            "jitter": gr.get("jitter"), "design": r.design, "cmsis_f32_err": cm, "ref32_err": ref,
            "cone_start_db": hist[0] if hist else None, "cone_end_db": hist[-1] if hist else None,
            "time_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "goals.md"))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    from dualdob.app.jittercheck import verify_jitter
    from dualdob.loops.jitter import jitter_budget
    from dualdob.platform import load_platform
    from dualdob.psdfile import example_psd_path, read_psd
    from dualdob.tuning.problem import TuneSpec

    p = load_platform()
    psd = read_psd(example_psd_path())
    base = TuneSpec(disturbance_psd=psd)
    off_disk = dict(min_disk_gm_db=0.0, min_disk_pm_deg=0.0)
    runs = [
        ("every default goal", base),
        ("without the disk-margin goals", replace(base, **off_disk)),
        ("without the ACC-only fallback goal", replace(base, acc_only_excess_db=float("inf"))),
        ("without the firmware goal (--firmware-format none)", replace(base, firmware_format="none")),
        ("without all three (no margin, fallback or firmware rows)", replace(base, acc_only_excess_db=float("inf"),
                                                                   firmware_format="none", **off_disk)),
        ("--firmware-format q31", replace(base, firmware_format="q31")),
        ("--firmware-format q15", replace(base, firmware_format="q15")),
        ("--firmware-format ref32 (the `_REF` realisation in float32)", replace(base, firmware_format="ref32")),
        ("--objective jitter", replace(base, objective="jitter")),
    ]
    res = []
    for label, spec in runs:
        print(f"tuning: {label}", file=sys.stderr)
        res.append(_run(p, spec, label))
    from dualdob.tuning.optimize import Stages

    cone_runs = []
    for label, spec in (runs[0], runs[3], runs[-1]):
        print(f"tuning with the cone programs: {label}", file=sys.stderr)
        cone_runs.append(_run(p, spec, label, Stages(certify="cone", certify_iter=3)))
    band, jit = res[0], res[-1]
    sims = {}
    designs = {"three loops": None, "paper": p.design("paper")}
    if "design" in band:
        designs["band-tuned"] = band["design"]
    if "design" in jit:
        designs["jitter-tuned"] = jit["design"]
    for k, d in designs.items():
        if d is None:
            continue
        print(f"simulating: {k}", file=sys.stderr)
        v = verify_jitter(p, d, psd, seeds=(0, 1, 2, 3), duration_s=20.0)
        sims[k] = {row.structure: row for row in v.rows}

    L = ["# Tuning goals: disk margins, fallback modes, firmware, jitter", "",
         "Generated by `bench/goals_price.py` (do not edit by hand; rerun it). Reference platform, its own models",
         "(`dualdob tune --band 1-20Hz --model platform`), 4 local refinements per run. The goals, their options",
         "and defaults:", "",
         "| goal | option | default | where it is enforced |", "|---|---|---|---|",
         "| balanced disk margin at u, r_a, v (`alpha = 1/max abs(S - 1/2)`) | `--min-disk-gm-db`, `--min-disk-pm-deg` |"
         " 6 dB and 30 deg (alpha 0.665), or the three loops' own alpha at a point when lower; an explicit goal three"
         " loops miss is refused | rows `abs(dm_p) <= abs(Den)/alpha` on a 240-point grid + the wide grid (search, cone"
         " programs), 20 000-point dense check |",
         "| ACC-DOB alone (`Cfp = 0`) in band | `--acc-only-excess-db` | 3 dB over three loops | rows"
         " `abs(Da) abs(P3) <= 10^(3/20) abs(P0)` on the band grid |",
         "| stable with `Cfa = 0`, `Cfp` on | (`--small-gain-margin`) | small-gain ratio `abs(Cfp (D B - Gp~ D~ A0))/abs(P3) <= 0.5`"
         " | row on the wide grid; exact multi-rate check of the loop with CFA, CFA_GA zeroed |",
         "| firmware realisability | `--firmware-format f32/q31/q15/ref32/none` | f32 | notch search box lower edge"
         " (`min_notch_hz`; ref32: the band's); exact check: every exported realisation measured against float64"
         " (ref32: the `_REF` realisation in float32 only), refused above 10x the bound (export's own check) |",
         "| LOS jitter | `--objective jitter`, `--disturbance-psd FILE` | band | integral goal (minimised, or"
         " reported when a PSD is given) |", "",
         "## Price of each goal on the band metric", "",
         "| run | band average [dB] | worst in band [dB] | disk PM u / r_a / v [deg] | disk GM v [dB] |"
         " ACC-only worst [dB] | notch box [Hz] | f_fa [Hz] | jitter [urad] | CMSIS f32 / `_REF` error |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res:
        if "error" in r:
            L.append(f"| {r['label']} | refused: {r['error']} | | | | | | | | |")
            continue
        jt = r["jitter"]["budgets"][r["design"].name]["total_urad"] if r.get("jitter") else float("nan")
        nb = r["notch_box_hz"] or [float("nan")] * 2
        L.append(f"| {r['label']} | {r['band_average_db']:+.2f} | {r['worst_inband_db']:+.2f} | "
                 + " / ".join(f"{r['disk_pm_deg'][q]:.1f}" for q in ("u", "r_a", "v"))
                 + f" | {r['disk_gm_db']['v']:.2f} | {r['acc_only_db']:+.2f} | {nb[0]:.3g}-{nb[1]:.3g} |"
                   f" {r['theta']['f_fa_hz']:.3g} | {jt:.2f} | {r['cmsis_f32_err']:.1e} / {r['ref32_err']:.1e} |")
    L += ["", "The last column is the worst measured error (of the output peak, 4000 samples of seeded white noise) of"
          " the four observer filters through the CMSIS f32 direct forms and through the header's own `_REF`"
          " realisation (the one its `_acc_dob_step`/`_pos_dob_step` run). The f32 goal is the CMSIS direct forms'"
          " limit: a firmware that runs `_REF` needs none of it: `--firmware-format ref32` checks only `_REF` in"
          " float32 and `dualdob export --format ref32` writes the header with the CMSIS f32 arrays that fail"
          " left out (docs/firmware.md), at the band average of the `ref32` row.", "",
          "Three loops: disk PM 61.4 / 62.6 / 43.7 deg (GM 7.38 dB at v); the paper's design: 52.0 / 56.9 /"
          " 30.9 deg, ACC-only +3.65 dB at 5.5 Hz (these from `dualdob analyze`, tests/test_diskmargin.py).", ""]
    L += ["## Which solver finds the design", "",
          "The default certificate is one cone program (cvxpy + Clarabel) at the refined point whose duals are"
          " checked against the exact problem's KKT multipliers (docs/tuning.md); its step is not taken, so the SLSQP"
          " refinement finds every design above. With the cone programs as the certificate (`Stages(certify='cone',"
          " certify_iter=3)`: cvxpy + Clarabel, convex-concave steps on every row, including the disk-margin,"
          " ACC-only and jitter goals), the minimised objective (band average, or the jitter in dB over three loops)"
          " when SLSQP hands over and after the cone programs:", "",
          "| run | after SLSQP [dB] | after the cone programs [dB] | moved by [dB] |", "|---|---|---|---|"]
    for r in cone_runs:
        if "error" in r or r["cone_start_db"] is None:
            continue
        L.append(f"| {r['label']} | {r['cone_start_db']:+.4f} | {r['cone_end_db']:+.4f} |"
                 f" {r['cone_start_db'] - r['cone_end_db']:+.2g} |")
    L += ["", "## Jitter budget: band-tuned vs jitter-tuned", "",
          "Spectrum: `data/base_rate_flat_1-20Hz.csv`, a flat base-rate PSD of 1e-4 (rad/s)^2/Hz over 1-20 Hz"
          " (2.5 deg/s RMS base rate; an assumed vehicle-mounted sight). Predicted (10 s record) per contribution,"
          " and simulated in the multi-rate loop (random-phase multisine of the PSD + the sensors' white noise,"
          " drifts off, 4 seeds of 20 s analysed over the last 10 s):", "",
          "| design | predicted total | disturbance | accel | gyro | ccd | simulated mean (min-max) |",
          "|---|---|---|---|---|---|---|"]
    for k, d in designs.items():
        b = jitter_budget(p, d, psd, label=k)
        pu = {c: v * 1e6 for c, v in b.parts_rad.items()}
        st = "no_dob" if d is None else "dual_dob"
        src = sims.get(k) or next(iter(sims.values()), None)
        sim = np.array(src[st].measured_rad) * 1e6 if src is not None else np.array([np.nan])
        L.append(f"| {k} | {b.total_rad * 1e6:.2f} | {pu['disturbance']:.2f} | {pu['accel white']:.2f} |"
                 f" {pu['gyro white']:.2f} | {pu['ccd']:.2f} | {sim.mean():.2f} ({sim.min():.2f}-{sim.max():.2f}) |")
    L += ["", "Reproduce one line: `dualdob verify design.json --disturbance-psd data/base_rate_flat_1-20Hz.csv --runs 4`.",
          ""]
    Path(a.out).write_text("\n".join(L))
    print(f"wrote {a.out}", file=sys.stderr)
    if a.json:
        Path(a.json).write_text(json.dumps([{k: v for k, v in r.items() if k != "design"} for r in res], indent=1,
                                           default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
