"""Snapshot of what the tuner returns, to compare before/after a refactor.

Run: ``.venv/bin/python bench/snapshot_results.py -o snapshot.json [--compare before.json]``.

For the reference platform, the perturbed platform of tests/conftest.py (true plant Ka +10 %,
wn -5 %, xi +20 %) and the reference at 4 kHz / 200 Hz (latency 1 frame), both families at the
default specification: band average [dB], theta and the linear coefficients; on the reference,
the design tuned on the identified model (simulated sweep -> identify, seeded) judged on the
true plant; the identified parameters; the second-order sections of the exported filters of
the paper design and of the default tuned design (what ``dualdob export`` writes). With
``--compare`` the differences to an earlier snapshot are printed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from dualdob.discretize import discretize_design
from dualdob.gaform import ga_rational
from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.platform import Rates, load_platform
from dualdob.tuning import TuneSpec, tune_compensators

FAMILIES = {"fixed-order": TuneSpec(), "paper": TuneSpec(family="paper")}



def platforms() -> dict:
    p = load_platform()
    return {"reference": p,
            "perturbed": p.with_changes(Ga=ga_rational(3.439 / 1720 * 1.1, 41.5 * 0.95, 0.35 * 1.2, 0.00035)),
            "4kHz/200Hz": p.with_changes(rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=1))}


def sos_of(platform, design) -> dict:
    dd = discretize_design(platform, design)
    return {k: np.asarray(getattr(dd, k).sos).tolist() for k in ("Cfa", "CfaGa", "Cfp", "CfpGp")}


def band_on_true(platform, design) -> float:
    r = loop_response(LoopBlocks.from_platform(platform, design), hz_to_rad(np.geomspace(1, 20, 200)))
    return float(np.mean(20 * np.log10(np.abs(r.Edual / r.E0))))


def snapshot() -> dict:
    out: dict = {"tuned": {}}
    for pname, p in platforms().items():
        for fname, spec in FAMILIES.items():
            run = tune_compensators(p, spec)
            r = run.result
            out["tuned"][f"{pname}/{fname}"] = {"band_average_db": r.evaluation.cost_db, "theta": r.theta.to_dict(),
                                                "x": r.x.tolist(), "y": r.y.tolist()}
            if pname == "reference" and fname == "fixed-order":
                out["sos/default tuned"] = sos_of(p, r.design)
                out["design/default tuned"] = {"Cfa": r.design.Cfa.to_dict(), "Cfp": r.design.Cfp.to_dict()}
    p = load_platform()
    out["sos/paper"] = sos_of(p, p.design("paper"))
    with tempfile.TemporaryDirectory() as d:
        for args in (["simulate", "sweep", "-o", f"{d}/sweep.h5"],
                     ["identify", f"{d}/sweep.h5", "-o", f"{d}/model.json"]):
            subprocess.run([sys.executable, "-m", "dualdob", *args], check=True, capture_output=True)
        doc = json.loads(Path(f"{d}/model.json").read_text())
        out["identified"] = {k: doc[k]["params"] if isinstance(doc.get(k), dict) and "params" in doc[k] else doc.get(k)
                             for k in ("Ga", "Gp")}
        run = tune_compensators(p, TuneSpec(), f"{d}/model.json")
        out["tuned"]["identified/fixed-order"] = {"band_average_db": run.result.evaluation.cost_db,
                                                  "on_true_plant_db": band_on_true(p, run.result.design),
                                                  "theta": run.result.theta.to_dict()}
    return out


def compare(a: dict, b: dict) -> None:
    for k in sorted(set(a["tuned"]) | set(b["tuned"])):
        ca, cb = a["tuned"].get(k, {}).get("band_average_db"), b["tuned"].get(k, {}).get("band_average_db")
        print(f"{k:28s} before {ca:+.4f} dB  after {cb:+.4f} dB  change {cb - ca:+.2e} dB")
    for key in ("sos/paper", "sos/default tuned"):
        for f in a[key]:
            sa, sb = np.asarray(a[key][f]), np.asarray(b[key][f])
            d = np.max(np.abs(sa - sb)) / np.max(np.abs(sa)) if sa.shape == sb.shape else np.inf
            print(f"{key:18s} {f:6s} max relative coefficient change {d:.2e}")
    print("identified:", "same" if a["identified"] == b["identified"] else f"{a['identified']} -> {b['identified']}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-o", "--output", default="snapshot.json")
    ap.add_argument("--compare", default=None)
    a = ap.parse_args()
    snap = snapshot()
    Path(a.output).write_text(json.dumps(snap, indent=1, default=float))
    if a.compare:
        compare(json.loads(Path(a.compare).read_text()), snap)


if __name__ == "__main__":
    main()
