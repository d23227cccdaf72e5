"""The report does not overstate: its banner, the plant of each row, a report without a design,
the promise table, and the one line of CMSIS arrays left out. Each from a hand-built record on
the bundled platform (no tuning run)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from dualdob.app.bandfigures import band_figures
from dualdob.app.htmlreport import Callout
from dualdob.app.report import (
    NO_DESIGN,
    PLANT_DENSE,
    PLANT_MEASURED,
    PLANT_MODEL,
    PLANT_TRUE,
    ReportInputs,
    _analysis,
    _verdict_section,
    build_report,
    promise_rows,
    verdict,
)
from dualdob.designdoc import DesignRecord
from dualdob.firmware.export import build_export, export_notes
from dualdob.tuning.designio import synthetic_model_file

from .test_demo_report import _Collect


def _doc(**extra):
    """A design.json of the paper design with every recorded row holding."""
    ok = {"value": 2.0, "limit": 6.0, "margin": 4.0, "freq_hz": 30.0}
    return DesignRecord.from_json({
        "schema": "dualdob.design", "version": 1, "name": "paper",
        "objective": {"band_average_db": -2.65, "worst_inband_db": 4.93, "worst_inband_freq_hz": 5.9},
        "constraints": {"peak |E_dual| [dB]": ok},
        "dense_check": {"points": 20000, "values": {"peak |E_dual| [dB]": ok}, "exceeded": [], "tolerance": 1e-3},
        "stability": {"stable": True, "spectral_radius": 0.99},
        "inputs": {"options": {"band_hz": [1.0, 20.0]}},
        **extra})


def _promise(holds_region=True):
    return {"constraint": "peak", "label": "peak |E_dual| [dB]", "unit": "dB", "limit": 6.0, "cells": [
        {"plant": "model", "value": 2.0, "freq_hz": 30.0, "holds": True},
        {"plant": "dense", "value": 2.1, "freq_hz": 30.5, "holds": True},
        {"plant": "measured", "value": 2.4, "freq_hz": 29.0, "holds": True},
        {"plant": "region", "value": 6.3 if not holds_region else 5.0, "freq_hz": 31.0, "holds": holds_region,
         "share": 0.93 if not holds_region else 1.0, "n_plants": 200}]}


def _model(platform, warnings=()):
    m = synthetic_model_file(platform)
    return replace(m, diagnostics={**m.diagnostics, "warnings": list(warnings)})


def _inputs(platform, doc, model=None):
    return ReportInputs(platform=platform, model=model, design=platform.design("paper"), design_doc=doc)


def _banner(inp):
    sec = _verdict_section(inp, _analysis(inp) if inp.design is not None else None)
    return next(i for i in sec.items if isinstance(i, Callout))


def test_banner_is_green_only_when_every_row_holds(platform):
    inp = _inputs(platform, _doc(), _model(platform))
    headline, ok, checks = verdict(inp, _analysis(inp))
    assert ok and all(c.ok is not False for c in checks) and _banner(inp).kind == "ok"
    # one NO row (a fit warning): not green, and the headline says why
    inp = _inputs(platform, _doc(), _model(platform, ["Gp fit: residual exceeds the stated noise"]))
    headline, ok, checks = verdict(inp, _analysis(inp))
    assert [c.what for c in checks if c.ok is False] == ["identified models without fit warnings"]
    assert not ok and _banner(inp).kind != "ok" and "1 fit warning(s)" in headline
    # a promise not held on the confidence region: red
    inp = _inputs(platform, _doc(promises=[_promise(holds_region=False)]), _model(platform))
    headline, ok, checks = verdict(inp, _analysis(inp))
    assert not ok and _banner(inp).kind == "fail" and "promise NOT held" in headline


def test_every_verdict_row_names_its_plant(platform):
    inp = _inputs(platform, _doc(promises=[_promise()]), _model(platform))
    _, _, checks = verdict(inp, _analysis(inp))
    on = {c.what: c.plant for c in checks}
    assert all(c.plant for c in checks), on
    assert on["closed loop stable (true plant of the platform file)"] == PLANT_TRUE
    assert on["closed loop stable (models the design was tuned on)"] == PLANT_MODEL
    assert on["every constraint met (tuning grid)"] == PLANT_MODEL
    assert on["every constraint met between the grid's points (20000 points)"] == PLANT_DENSE
    assert on["identified models without fit warnings"] == PLANT_MEASURED
    band = {c.plant: c for c in checks if c.what.startswith("band figures")}
    assert set(band) == {PLANT_MODEL, PLANT_TRUE}
    assert "-2.65 dB" in band[PLANT_MODEL].figure           # design.json's, on the model
    assert on["every promise held (design.json promise table)"] == (
        "model (tuning grid), model (dense grid), measured FRF, confidence region")


def test_true_plant_band_figures_are_the_tuners_metric(platform):
    """On the platform's own models (model = true plant) the report's band figures of the paper's
    design are the tuner's evaluation of it (its grids and cone-program algebra, another code
    path). Measured: they agree to 1.5e-5 dB (the paper family rebuilds Cfa from the file's
    rounded coefficients); the tolerance is 10x that."""
    from dualdob.tuning.families import PaperFamily
    from dualdob.tuning.problem import TuneSpec, evaluate
    from dualdob.tuning.run import context_for

    d = platform.design("paper")
    ctx = context_for(platform, TuneSpec(band_hz=(1.0, 20.0)))
    pf = PaperFamily(ctx.family.ga_model)
    ev = evaluate(ctx.with_family(pf), *pf.from_paper(d.Cfa, d.Cfp))
    b = band_figures(platform, d, (1.0, 20.0))
    # 10x the measured 1.5e-5 dB (see above); the worst frequency is the same grid point (measured equal)
    assert b.band_average_db == pytest.approx(ev.band_average_db, abs=1.5e-4)
    assert b.worst_db == pytest.approx(ev.worst_inband_db, abs=1.5e-4)
    assert b.worst_freq_hz == pytest.approx(ev.worst_inband_hz, rel=1e-9)
    inp = _inputs(platform, _doc())
    _, _, checks = verdict(inp, _analysis(inp))
    row = next(c for c in checks if c.what.startswith("band figures on the true plant"))
    assert f"band average {b.band_average_db:+.2f} dB, worst in band {b.worst_db:+.2f} dB" in row.figure


@pytest.mark.parametrize("with_model", [True, False])
def test_a_report_without_a_design_says_so_and_draws_none(platform, with_model):
    model = _model(platform, ["a fit warning"]) if with_model else None
    html = build_report(ReportInputs(platform=platform, model=model))
    p = _Collect()
    p.feed(html)
    assert NO_DESIGN in html and 'class="callout warn"' in html and 'class="callout ok"' not in html
    assert not {"fig-rejection", "fig-acc_dob", "fig-fallback", "fig-errors"} & set(p.figures)
    assert not {"tab-constraints", "tab-predicted_rejection", "tab-coefficients", "tab-table1"} & set(p.tables)
    assert ("Dual-DOB (paper)" not in html) and ("tuned design" not in html)
    if with_model:
        assert [r[0] for r in p.tables["tab-verdict"][1:]] == ["identified models without fit warnings"]
        assert "fig-fit" in p.figures


def test_promise_table_is_rendered_from_the_record(platform):
    doc = _doc(promises=[_promise(holds_region=False),
                         {"constraint": "in_band_excess", "label": "in-band excess [dB]", "unit": "dB", "limit": 0.5,
                          "cells": [{"plant": "model", "value": -4.1, "freq_hz": 1.0, "holds": True}]}])
    rows = promise_rows(doc.promises)
    assert rows[0] == ["peak |E_dual| [dB]", "6", "2 at 30 Hz", "2.1 at 30.5 Hz", "2.4 at 29 Hz",
                       "6.3 at 31 Hz NO (holds on 93 % of 200)", "NO"]
    assert rows[1] == ["in-band excess [dB]", "0.5", "-4.1 at 1 Hz", "-", "-", "-", "yes"]
    html = build_report(ReportInputs(platform=platform, design=platform.design("paper"), design_doc=doc,
                                     verify_settings={"duration_s": 2.0, "transient_s": 1.0, "freqs_hz": [2.0]}))
    p = _Collect()
    p.feed(html)
    assert p.tables["tab-promises"][0] == ["constraint", "limit", "model (tuning grid)", "model (dense grid)",
                                           "measured FRF", "confidence region", "holds everywhere"]
    assert p.tables["tab-promises"][1:] == rows
    verdict_rows = {r[0]: r for r in p.tables["tab-verdict"][1:]}
    row = verdict_rows["every promise held (design.json promise table)"]
    assert row[1] == "NO" and "1 of 2 constraints hold on every plant set" in row[2]
    assert "not held: peak |E_dual| [dB] on confidence region 6.3 (limit 6) at 31 Hz, on 93% of its plants" in row[2]
    # a record without promises has no such section
    assert "tab-promises" not in build_report(ReportInputs(platform=platform, design=platform.design("paper"),
                                                           design_doc=_doc(), verify_settings={
                                                               "duration_s": 2.0, "transient_s": 1.0,
                                                               "freqs_hz": [2.0]}))


def test_cmsis_arrays_left_out_in_one_line(platform):
    """The export's per-array "left out" warnings become one line naming every left-out array
    (exp.omitted, the header's _OMITTED macros) with its measured error; the other warnings stay,
    in order. Without a left-out array the notes are the warnings."""
    exp = build_export(platform, platform.design("paper"), formats=("f32", "q31"), target="cmsis-f32")
    assert exp.omitted == {"CFA_GA": ("q31",)}
    notes = export_notes(exp)
    per_array = [w for w in exp.warnings if " left out: " in w]
    assert len(per_array) == 1
    assert notes[:-1] == [w for w in exp.warnings if w not in per_array]
    line = notes[-1]
    assert line.startswith("CMSIS arrays left out of the header") and "\n" not in line
    assert f"CFA_GA q31 {exp.get('CFA_GA').measured['q31'].error:.2g}" in line
    assert "cmsis-f32 runs the _CMSIS_F32 arrays (see the warnings above)" in line
    # the CMSIS f32 target alone: nothing left out, the notes are the warnings
    clean = build_export(platform, platform.design("paper"), formats=("f32",), target="cmsis-f32")
    assert clean.omitted == {} and clean.warnings and export_notes(clean) == list(clean.warnings)
