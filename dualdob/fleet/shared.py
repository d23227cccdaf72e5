r"""One design for the whole lot (``dualdob tune --fleet fleet/``) and what it costs each unit.

Nominal model. The observers of a shared design need one ``Ga~``, ``Gp~``: those of the
*medoid* unit, the identified unit nearest the lot's robust location (smallest Mahalanobis
``d^2`` of :mod:`dualdob.fleet.outliers`; the unit of median ``wn`` when the lot is too small
for the statistic). Its ``model.json`` (with its measured FRF) is the tuner's nominal model.

Robust set. To the tuner's own robust set (the box around the nominal model,
:func:`dualdob.tuning.problem.robust_grids`) every other identified unit adds its identified
plant ``Ga_i`` (with the hold delay) on the same 32-point grid as a robust-set plant
(``Grid.build(blocks, w, Ga_frf=Ga_i)``): both small-gain ratios
``|Cfp (D B - Gp~ D~ A)| / |P0|`` and ``|(Ga_i - Ga~) Cfa| / |P3|`` stay ``<= 1 - robust_margin``
for each unit, a stability certificate of the shared design on every unit (DESIGN.md §2).
Units flagged as outliers (``outliers.json``) are left out (a cracked unit is repaired, not
designed for) unless ``include_outliers``; units that failed identification are left out.

Cost per unit. Each unit's own design (``fleet/<unit>/design.json``) and the shared design are
evaluated on the unit's identified plant with the tuner's metric (mean of
``20 log10 |E_dual/E_0|`` over the 200 in-band frequencies, :data:`dualdob.tuning.problem.N_BAND`)
and the white-noise LOS RMS (:func:`dualdob.loops.noise.noise_budget`); the shared design's
multi-rate stability on each unit is checked exactly (:func:`dualdob.sim.multirate_stability`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import click
import numpy as np

from dualdob.atomic import write_text_atomic
from dualdob.designfile import load_design, write_design
from dualdob.errors import DualdobInputError
from dualdob.loops.algebra import Grid, LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.loops.noise import noise_budget
from dualdob.modelfile import load_model
from dualdob.sim import multirate_stability
from dualdob.tuning import RunOptions, optimize
from dualdob.tuning.designio import design_document, resolve_models
from dualdob.tuning.problem import N_BAND
from dualdob.tuning.run import TuneRun, context, paper_metrics

from .runner import read_unit_record
from .summary import lot_outlier_report

__all__ = ["LotUnit", "SharedDesign", "lot_units", "tune_shared", "unit_cost", "run_tune_fleet"]


@dataclass(frozen=True)
class LotUnit:
    """An identified unit of a fleet folder: its name, model and own design (if tuned)."""

    name: str
    model: Any
    design_path: Path | None
    d2: float


@dataclass
class SharedDesign:
    """Result of :func:`tune_shared`.

    Attributes
    ----------
    run : dualdob.tuning.TuneRun
    document : dict
        The ``design.json`` object, with a ``fleet`` entry (nominal unit, units in the robust
        set, excluded units, per-unit costs).
    rows : list of dict
        Per unit: own and shared band average [dB], noise RMS [urad], shared design stable.
    """

    run: Any
    document: dict
    rows: list[dict]


def lot_units(fleet_dir: str | Path, *, include_outliers: bool = False) -> tuple[list[LotUnit], list[dict]]:
    """The identified units of a ``fleet run`` folder (medoid first) and the excluded ones with reasons.

    Raises
    ------
    DualdobInputError
        Not a fleet folder, or no identified unit in it.
    """

    root = Path(fleet_dir)
    if not root.is_dir():
        raise DualdobInputError.on(None, f"{{fleet_dir}} {fleet_dir}: no such folder; pass the -o folder of `dualdob fleet run`")
    records = {p.name: r for p in sorted(root.iterdir()) if p.is_dir() and (r := read_unit_record(p)) is not None}
    if not records:
        raise DualdobInputError.on(None, f"{{fleet_dir}} {fleet_dir}: holds no unit results (<unit>/unit.json); run "
                                   f"`dualdob fleet run SWEEPS -o {fleet_dir}` first")
    rep = lot_outlier_report(records)
    d2 = dict(zip(rep.names, rep.d2))
    units, excluded = [], []
    for name, rec in records.items():
        mp = root / name / "model.json"
        if rec.identified is None or not mp.is_file():
            excluded.append({"unit": name, "reason": f"not identified ({rec.reason or rec.status})"})
            continue
        if name in rep.outliers and not include_outliers:
            excluded.append({"unit": name, "reason": f"outlier (d^2 = {d2[name]:.4g} > {rep.threshold_d2:.4g})"})
            continue
        dp = root / name / "design.json"
        units.append(LotUnit(name, load_model(mp), dp if dp.is_file() else None, float(d2.get(name, np.nan))))
    if not units:
        raise DualdobInputError.on(None, f"{{fleet_dir}} {fleet_dir}: no identified unit to design for "
                                   f"({len(excluded)} excluded); check fleet.csv")
    if all(np.isfinite(u.d2) for u in units):
        units.sort(key=lambda u: u.d2)
    else:   # too few units for the statistic: the medoid of the lot in log Ka, wn, xi (scaled by their spread)
        X = np.log(np.abs([[u.model.Ga.params[k].value for k in ("Ka", "wn", "xi")] for u in units]))
        X = (X - np.median(X, axis=0)) / np.maximum(X.std(axis=0), 1e-12)
        k = int(np.argmin(np.abs(X[:, None, :] - X[None, :, :]).sum(axis=(1, 2))))
        units = [units[k]] + units[:k] + units[k + 1:]
    return units, excluded


def _unit_grid(ctx: Any, model: Any) -> Any:
    """The robust-set grid of one unit: its identified ``Ga`` (with the hold delay and its own dead time) on the
    robust set's frequencies."""

    # the frequencies of the tuner's own robust set (robust_grids), so every robust row is alike
    w = ctx.robust[0].w if ctx.robust else 2 * np.pi * frequency_grid(0.5, 200.0, 32)
    s = 1j * w
    H = model.Ga.tf(s) * np.exp(-s * (ctx.blocks.plant_delay_s + model.Ga.dead_time_s))
    return Grid.build(ctx.blocks, w, Ga_frf=H)


def unit_cost(platform: Any, model: Any, design: Any, band_hz: tuple[float, float]) -> dict[str, Any]:
    """``design`` on a unit's identified plant: band average and worst in-band [dB], noise RMS [urad], stability."""

    p = resolve_models(platform, model).platform
    r = loop_response(LoopBlocks.from_platform(p, design), hz_to_rad(frequency_grid(band_hz[0], band_hz[1], N_BAND)))
    imp = 20 * np.log10(np.abs(r.Edual / r.E0))
    return {"band_average_db": float(np.mean(imp)), "worst_inband_db": float(np.max(imp)),
            "noise_rms_urad": float(noise_budget(p, design).rms_rad * 1e6),
            "stable": bool(multirate_stability(p, design).stable)}


def tune_shared(platform: Any, spec: Any, units: Sequence[LotUnit], options: Any = None) -> Any:
    """Tune one design on the medoid unit's model with every other unit in the robust set; a TuneRun
    (``options``: a :class:`dualdob.tuning.RunOptions`, default its defaults)."""

    spec.validate(platform)
    inputs = resolve_models(platform, units[0].model)
    ctx = context(inputs, spec)
    ctx = replace(ctx, robust=[*ctx.robust, *(_unit_grid(ctx, u.model) for u in units[1:])])
    res = optimize.find_certified_design(ctx, platform=inputs.platform, options=options or RunOptions(),
                                         design_models={"Ga_model": inputs.platform.Ga_model,
                                                        "Gp_model": inputs.platform.Gp_model,
                                                        "model_delay_s": inputs.model_delay_s})
    return TuneRun(res, ctx, inputs)


def run_tune_fleet(fleet_dir: str, platform: Any, spec: Any, out_path: str, *, run_options: Any,
                   options: dict[str, Any], include_outliers: bool = False, model: str | None = None) -> SharedDesign:
    """``dualdob tune --fleet``: the shared design to ``out_path`` (design.json with a ``fleet`` entry),
    ``<fleet>/shared_design.csv`` beside it, the comparison printed (``run_options``: a
    :class:`dualdob.tuning.RunOptions`; ``options``: what design.json records as its inputs).

    Raises
    ------
    DualdobInputError
        ``model`` given (the lot's medoid unit is the nominal model), or :func:`lot_units`'s errors.
    """

    if model is not None:
        raise DualdobInputError.on(None, "{fleet_dir} and {model} exclude each other: with {fleet_dir} the nominal model "
                                   "is the lot's medoid unit; drop {model}")
    units, excluded = lot_units(fleet_dir, include_outliers=include_outliers)
    run = tune_shared(platform, spec, units, run_options)
    shared = run.result.design
    rows = []
    for u in units:
        own = unit_cost(platform, u.model, load_design(u.design_path), spec.band_hz) if u.design_path else None
        sh = unit_cost(platform, u.model, shared, spec.band_hz)
        rows.append({"unit": u.name, "own": own, "shared": sh,
                     "cost_band_db": None if own is None else sh["band_average_db"] - own["band_average_db"],
                     "cost_noise_db": None if own is None else 20 * np.log10(sh["noise_rms_urad"] / own["noise_rms_urad"])})
    doc = design_document(run.result, run.ctx, run.inputs, platform, {**options, "fleet": str(fleet_dir)},
                          paper_metrics(run, platform)).to_json()
    costs = [r["cost_band_db"] for r in rows if r["cost_band_db"] is not None]
    doc["fleet"] = {"folder": str(fleet_dir), "nominal_unit": units[0].name,
                    "robust_set_units": [u.name for u in units[1:]], "excluded": excluded,
                    "definition": "per unit: the unit's own design and the shared design on the unit's identified "
                                  "plant; band average = mean of 20 log10|E_dual/E_0| over the band [dB]; noise = "
                                  "white-noise LOS RMS [urad]; cost = shared - own",
                    "units": rows,
                    "all_stable": all(r["shared"]["stable"] for r in rows),
                    "cost_band_db": {"mean": float(np.mean(costs)), "max": float(np.max(costs))} if costs else None}
    write_design(out_path, doc)
    head = "unit,own_band_average_db,shared_band_average_db,cost_band_db,own_noise_urad,shared_noise_urad,cost_noise_db,shared_stable\n"

    def f(x: Any) -> str:
        return "" if x is None else (f"{x:.6g}" if isinstance(x, float) else str(x))
    body = "".join(",".join([r["unit"], f(r["own"] and r["own"]["band_average_db"]), f(r["shared"]["band_average_db"]),
                             f(r["cost_band_db"]), f(r["own"] and r["own"]["noise_rms_urad"]),
                             f(r["shared"]["noise_rms_urad"]), f(r["cost_noise_db"]),
                             "1" if r["shared"]["stable"] else "0"]) + "\n" for r in rows)
    csv_path = Path(fleet_dir) / "shared_design.csv"
    write_text_atomic(csv_path, head + body)
    ev = run.result.evaluation
    click.echo(f"shared design for {len(units)} units of {fleet_dir} (nominal model: {units[0].name}; "
               f"{len(units) - 1} units in the robust set; excluded: "
               + (", ".join(f"{e['unit']} ({e['reason']})" for e in excluded) or "none") + ")")
    click.echo(f"band-average 20log10|E_dual/E_0| on the nominal model {ev.cost_db:+.2f} dB, worst in band "
               f"{ev.worst_inband_db:+.2f} dB; stable on every unit: {'yes' if doc['fleet']['all_stable'] else 'NO'}")
    click.echo(f"  {'unit':12s} {'own [dB]':>9s} {'shared':>9s} {'cost':>7s} | {'own [urad]':>10s} {'shared':>8s} "
               f"{'cost [dB]':>9s}")
    for r in rows:
        o = r["own"]
        click.echo(f"  {r['unit']:12s} {o['band_average_db'] if o else float('nan'):9.2f} "
                   f"{r['shared']['band_average_db']:9.2f} {r['cost_band_db'] if o else float('nan'):+7.2f} | "
                   f"{o['noise_rms_urad'] if o else float('nan'):10.2f} {r['shared']['noise_rms_urad']:8.2f} "
                   f"{r['cost_noise_db'] if o else float('nan'):+9.2f}")
    if costs:
        click.echo(f"the shared design costs {np.mean(costs):+.2f} dB of band average on average "
                   f"(worst unit {np.max(costs):+.2f} dB) against each unit's own design")
    click.echo(f"wrote {out_path} and {csv_path}")
    return SharedDesign(run, doc, rows)
