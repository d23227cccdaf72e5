"""The fleet summary: ``fleet.csv`` (one row per unit) and the self-contained ``fleet.html``.

Columns of ``fleet.csv``: ``unit, status, reason, stage``; per ``Ga`` parameter ``P`` in Ka,
wn [rad/s], xi, Ta [s]: ``P, P_lo, P_hi`` (95 % interval); ``Gp_T1, Gp_T2`` [s] (lag2 form) or
``Gp_wv`` [rad/s], ``Gp_xv`` (resonant form) of ``Gp``, each with ``_lo, _hi``;
``band_average_db, worst_inband_db`` (20 log10 |E_dual/E_0| over the design band);
``improvement_<f>hz_db`` at 1, 2, 3, 5, 10, 15 and 20 Hz; classical margins of the dual-DOB
loops ``gm_<loop>_db, pm_<loop>_deg`` (acceleration, velocity, position; identified plant);
``disk_margin_*`` when design.json carries disk margins; ``noise_rms_urad`` (white-noise LOS
RMS, tuned) and ``noise_increase_db`` (over three loops); ``dual_dob_rms_<f>hz_urad``
(verification, when run); ``stable``; ``mahalanobis_d2``, ``outlier``; ``time_s``.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from dualdob.atomic import write_text_atomic
from dualdob.designdoc import PredictedRejection

from .app import htmlreport, plotting
from .outliers import PARAMS, OutlierReport, lot_outliers
from .record import LoopMargins, ParamEstimate, UnitAnalysis, UnitIdentification, UnitRecord, UnitTuned, UnitVerification

#: Gp~ parameters of either form (sysid.gpform): a unit's row fills those of the form it was fitted in.
GP_PARAMS = ("T1", "T2", "wv", "xv")

__all__ = ["UnitTuned", "lot_outlier_report", "csv_rows", "write_csv", "write_html", "REPORT_FREQS_HZ"]

REPORT_FREQS_HZ = (1.0, 2.0, 3.0, 5.0, 10.0, 15.0, 20.0)


def lot_outlier_report(records: Mapping[str, UnitRecord], *, alpha: float = 0.01) -> OutlierReport:
    """:func:`dualdob.fleet.outliers.lot_outliers` over the identified units of ``records``."""
    names, vals, covs = [], [], []
    for name in sorted(records):
        ident = records[name].identified
        if ident is None:
            continue
        names.append(name)
        vals.append({k: v.value for k, v in ident.Ga.items()})
        c = ident.covariance
        covs.append(None if c is None else (c.params, np.asarray(c.matrix, float)))
    return lot_outliers(names, vals, covs, alpha=alpha)


def _fmt(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return "1" if x else "0"
    if isinstance(x, float):
        return "" if not math.isfinite(x) else f"{x:.6g}"
    return str(x)


def _flat_numbers(prefix: str, obj: Any, out: dict[str, Any]) -> None:
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            _flat_numbers(f"{prefix}_{k}", v, out)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix] = float(obj)


def _param_columns(prefix: str, params: Mapping[str, ParamEstimate] | None, names: Sequence[str],
                   row: dict[str, Any]) -> None:
    """``<prefix><k>, <prefix><k>_lo, <prefix><k>_hi`` of each parameter ``k`` in ``names`` (None: not fitted)."""
    for k in names:
        p = (params or {}).get(k)
        ci = p.ci95 if p is not None else None
        row[f"{prefix}{k}"] = p.value if p is not None else None
        row[f"{prefix}{k}_lo"] = ci[0] if ci else None
        row[f"{prefix}{k}_hi"] = ci[1] if ci else None


def _tuned_columns(tu: UnitTuned, an: UnitAnalysis, row: dict[str, Any]) -> None:
    """The design's columns: band figures, improvement at :data:`REPORT_FREQS_HZ`, margins, disk margins, noise."""
    row["band_average_db"] = tu.band_average_db
    row["worst_inband_db"] = tu.worst_inband_db
    pr = tu.predicted_rejection or PredictedRejection()
    imp = dict(zip(pr.freq_hz, pr.improvement_dual_db))
    for f in REPORT_FREQS_HZ:
        row[f"improvement_{f:g}hz_db"] = imp.get(f)
    for loop in ("acceleration", "velocity", "position"):
        m = an.margins.get(loop) or LoopMargins()
        row[f"gm_{loop}_db"] = m.gain_margin_db
        row[f"pm_{loop}_deg"] = m.phase_margin_deg
    if tu.disk_margins is not None and tu.disk_margins.keys != ():
        _flat_numbers("disk_margin", tu.disk_margins.to_json(), row)
    row["noise_rms_urad"] = tu.noise_rms_urad
    row["noise_increase_db"] = tu.noise_increase_db


def _unit_row(name: str, r: UnitRecord, d2: float | None, report: OutlierReport) -> dict[str, Any]:
    """The row of unit ``name`` in ``fleet.csv`` (module docstring); ``d2`` None: not in the statistic."""
    row: dict[str, Any] = {"unit": name, "status": r.status, "reason": r.reason, "stage": r.stage}
    ident = r.identified or UnitIdentification()
    _param_columns("", ident.Ga, PARAMS, row)
    # the columns of either Gp form (lag2: T1, T2; resonant: wv, xv), with intervals
    _param_columns("Gp_", ident.Gp, GP_PARAMS, row)
    an = r.analysis or UnitAnalysis()
    _tuned_columns(r.tuned or UnitTuned(), an, row)
    ver = r.verify or UnitVerification()
    for f, v in zip(ver.freq_hz, ver.rms_urad.get("dual_dob", [])):
        row[f"dual_dob_rms_{f:g}hz_urad"] = v
    row["stable"] = an.stable
    row["mahalanobis_d2"] = None if d2 is None or not np.isfinite(d2) else float(d2)
    row["outlier"] = (name in report.outliers) if np.isfinite(report.threshold_d2) and d2 is not None else None
    row["time_s"] = r.timings_s.get("total")
    return row


def csv_rows(records: Mapping[str, UnitRecord], report: OutlierReport) -> tuple[list[str], list[dict[str, Any]]]:
    """Header and rows of ``fleet.csv`` (module docstring)."""
    d2 = dict(zip(report.names, report.d2))
    rows = [_unit_row(name, records[name], d2.get(name), report) for name in sorted(records)]
    header: list[str] = []
    for row in rows:
        for k in row:
            if k not in header:
                header.append(k)
    return header, rows


def write_csv(path: Path, records: Mapping[str, UnitRecord], report: OutlierReport) -> None:
    """Write ``fleet.csv`` atomically."""
    header, rows = csv_rows(records, report)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([_fmt(row.get(k)) for k in header])
    write_text_atomic(path, buf.getvalue())


def _param_figure(records: Mapping[str, UnitRecord], report: OutlierReport) -> Any:
    fig, ax = plotting.new_figure(2, 2, figsize=(9.0, 6.5))
    for a, k in zip(ax.ravel(), PARAMS):
        vals = {name: r.identified.Ga.get(k) if r.identified else None for name, r in sorted(records.items())}
        vals = {n: p.value for n, p in vals.items() if p is not None}
        if not vals:
            a.axis("off")
            continue
        med = float(np.median(list(vals.values())))
        rel = {n: 100.0 * (v / med - 1.0) for n, v in vals.items()}
        lot = [v for n, v in rel.items() if n not in report.outliers]
        out = [v for n, v in rel.items() if n in report.outliers]
        bins = np.linspace(min(rel.values()) - 0.5, max(rel.values()) + 0.5, max(8, min(60, 4 * int(np.sqrt(len(rel))))))
        a.hist([lot, out] if out else [lot], bins=bins, stacked=True, color=["tab:blue", "tab:red"][:2 if out else 1],
               label=["lot", "outliers"][:2 if out else 1])
        a.set_xlabel(f"{k}: deviation from the lot median [%] (median {med:.4g})")
        a.set_ylabel("units")
        a.legend(loc="best", fontsize=8)
        a.grid(True, alpha=0.3)
    fig.suptitle("identified Ga parameters of the lot")
    fig.tight_layout()
    return htmlreport.Figure(htmlreport.figure_png(fig), "Identified Ga parameters, as deviations from the lot's median "
                             "[%]; the outliers found (red) stacked on the lot (blue).", "parameters")


def _curve_figures(records: Mapping[str, UnitRecord], report: OutlierReport, per_figure: int = 30
                   ) -> list[Any]:
    curves = {n: r.analysis.curve for n, r in sorted(records.items()) if r.analysis and r.analysis.curve}
    if not curves:
        return []
    f = np.asarray(next(iter(curves.values())).freq_hz, float)
    Y = np.array([c.improvement_dual_db for c in curves.values() if len(c.improvement_dual_db) == f.size])
    lo, med, hi = np.percentile(Y, [5, 50, 95], axis=0)
    figs = []
    names = list(curves)
    fig, ax = plotting.new_figure(1, 1, figsize=(8.0, 4.5))
    a = ax[0, 0]
    for n in names:
        y = curves[n].improvement_dual_db
        a.semilogx(f, y, color="tab:red" if n in report.outliers else "0.6", lw=1.2 if n in report.outliers else 0.6)
    a.fill_between(f, lo, hi, color="tab:blue", alpha=0.2, label="lot 5-95 %")
    a.semilogx(f, med, color="tab:blue", lw=2, label="lot median")
    a.axhline(0, color="k", lw=0.8, ls=":")
    a.set_xlabel("frequency [Hz]")
    a.set_ylabel("20 log10 |E_dual / E_0| [dB]")
    a.grid(True, which="both", alpha=0.3)
    a.legend(loc="lower right", fontsize=8)
    figs.append(htmlreport.Figure(htmlreport.figure_png(fig), "Every unit's rejection improvement over three loops "
                                  "(its own design on its identified plant; outliers in red) against the lot's median "
                                  "and 5-95 % band.", "rejection-lot"))
    for start in range(0, len(names), per_figure):
        chunk = names[start:start + per_figure]
        cols = 6
        rows_ = int(math.ceil(len(chunk) / cols))
        fig, ax = plotting.new_figure(rows_, cols, figsize=(12.0, 1.9 * rows_ + 0.5))
        for i, a in enumerate(ax.ravel()):
            if i >= len(chunk):
                a.axis("off")
                continue
            n = chunk[i]
            a.fill_between(f, lo, hi, color="tab:blue", alpha=0.2)
            a.semilogx(f, med, color="tab:blue", lw=0.8)
            a.semilogx(f, curves[n].improvement_dual_db, color="tab:red" if n in report.outliers else "k", lw=1.0)
            a.set_title(n + (" (outlier)" if n in report.outliers else ""), fontsize=8)
            a.tick_params(labelsize=6)
            a.set_ylim(min(-30.0, float(np.min(Y)) - 2), max(10.0, float(np.max(Y)) + 2))
            a.grid(True, which="both", alpha=0.2)
        fig.tight_layout()
        figs.append(htmlreport.Figure(htmlreport.figure_png(fig), f"Units {chunk[0]} to {chunk[-1]}: the unit's "
                                      "20 log10 |E_dual/E_0| [dB] over 0.1-500 Hz (black; red for an outlier) on the "
                                      "lot's 5-95 % band (shaded) and median.", f"rejection-{start}"))
    return figs


def write_html(path: Path, records: Mapping[str, UnitRecord], report: OutlierReport, *, title: str,
               facts: Sequence[str] = ()) -> None:
    """Write the self-contained ``fleet.html`` atomically."""
    H = htmlreport
    n = len(records)
    failed = [k for k, r in records.items() if not r.passed]
    header, rows = csv_rows(records, report)
    sections = [H.Section("Lot", [f"{n} units: {n - len(failed)} passed, {len(failed)} failed.", *facts])]
    if failed:
        sections.append(H.Section("Failed units", items=[H.Table(["unit", "reason"], [[k, str(records[k].reason)]
                                                                                   for k in sorted(failed)], "failed")]))
    out_par = [f"Statistic: {report.statistic}.",
               f"False-alarm probability per lot alpha = {report.alpha:g}; threshold d^2 = {report.threshold_d2:.4g} "
               f"({len(report.params)} parameters, {report.n_used} units in the robust estimate)." if np.isfinite(report.threshold_d2)
               else report.note,
               "Outliers: " + (", ".join(report.outliers) if report.outliers else "none") + "."]
    if report.scatter.size:
        out_par.append("Robust production spread (relative, 1 sigma): " + ", ".join(
            f"{k} {100 * math.sqrt(max(report.scatter[i, i], 0.0)):.2f} %" for i, k in enumerate(report.params)) + ".")
    d2rows = sorted(((nm, v) for nm, v in zip(report.names, report.d2) if np.isfinite(v)), key=lambda t: -t[1])
    items: list[Any] = [_param_figure(records, report)]
    if d2rows:
        items.append(H.Table(["unit", "d^2", "outlier"], [[nm, f"{v:.4g}", "yes" if nm in report.outliers else ""]
                                                         for nm, v in d2rows[:max(10, len(report.outliers))]],
                             "mahalanobis", "Largest squared Mahalanobis distances"))
    sections.append(H.Section("Parameters and outliers", out_par, items))
    curves = _curve_figures(records, report)
    if curves:
        sections.append(H.Section("Rejection: each unit against the lot", [], curves))
    cols = [c for c in ("unit", "status", "Ka", "wn", "xi", "Ta", "band_average_db", "worst_inband_db", "gm_position_db",
                        "pm_position_deg", "noise_rms_urad", "mahalanobis_d2", "outlier") if c in header]
    sections.append(H.Section("Units", ["Every column is in fleet.csv."],
                              [H.Table(cols, [[_fmt(r.get(c)) for c in cols] for r in rows], "units")]))
    write_text_atomic(path, H.render(title, sections))
