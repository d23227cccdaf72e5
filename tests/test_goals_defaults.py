"""The disk-margin, fallback and firmware goals in the tuner: defaults that hold, refusals, the kernel's disk-margin rows.

Oracles: the disk margins of loops.diskmargin (themselves checked against control.disk_margins
in test_diskmargin.py), the exporter's own measured-accuracy check (export must accept the
default design), the exact multi-rate loop for the Cfa = 0 fallback, and the 4000-point jitter
budget of loops.jitter for the jitter-tuned design.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualdob.errors import SpecificationError
from dualdob.firmware import check_realisable, export_header
from dualdob.loops.algebra import Grid, LoopBlocks, loop_response, loop_terms
from dualdob.loops.analysis import dense_grid_hz
from dualdob.loops.diskmargin import BREAK_POINTS, alpha_for_margins, disk_margins, point_sensitivities
from dualdob.loops.jitter import jitter_budget
from dualdob.psdfile import example_psd_path, read_psd, write_psd
from dualdob.tuning import RunOptions, TuneSpec, tune_compensators
from dualdob.tuning.goalsreport import acc_only_excess
from dualdob.tuning.run import context_for


@pytest.fixture
def default_run(default_tune):
    """``tune_compensators(platform, TuneSpec(), options=RunOptions(starts=4))`` (tests/conftest.py: the session's)."""
    return default_tune


def test_kernel_disk_rows_are_the_disk_margin_sensitivities(platform):
    d = platform.design("paper")
    b = LoopBlocks.from_platform(platform, d)
    w = 2 * np.pi * np.geomspace(0.1, 2000, 300)
    g = Grid.build(b.with_(Cfa=d.Cfa * 0.0, Cfp=d.Cfp * 0.0), w)
    t = loop_terms(g, d.Cfa(1j * w), d.Cfp(1j * w), GpmCfp=(b.Gp_model * d.Cfp)(1j * w))
    S = point_sensitivities(loop_response(b, w))
    # the kernel's rows against the closed forms' sensitivities: measured 6.1e-13 relative (the
    # smallest S, where dm_p / Den nearly cancels the 0.5); 1e-9 is > 1000x
    for p in BREAK_POINTS:
        np.testing.assert_allclose(t.get(f"dm_{p}") / t.Den + 0.5, S[p], rtol=1e-9, err_msg=p)


def test_default_design_meets_every_default_goal(platform, default_run, tmp_path):
    r = default_run.result
    assert r.evaluation.feasible and r.stability["stable"]
    # disk margins on the dense grid, refined: 6 dB / 30 deg (three loops are above it at every point)
    dm = disk_margins(LoopBlocks.from_platform(platform, r.design), dense_grid_hz(platform))
    for p in BREAK_POINTS:
        assert dm[p].alpha >= alpha_for_margins(6.0, 30.0) * (1 - 1e-6), p
        assert dm[p].gain_margin_db >= 6.0 - 1e-4 and dm[p].phase_margin_deg >= 30.0
    # ACC-DOB alone within 3 dB of three loops over the band (2000 points); Cfa = 0 stable
    assert acc_only_excess(platform, r.design, (1.0, 20.0))["worst_db"] <= 3.0 + 1e-3
    assert r.stability["cfa_off"]["stable"]
    # the exporter's own check of the default target accepts it, and export writes the header
    assert check_realisable(platform, r.design).ok
    exp = export_header(platform, r.design, formats="f32")
    assert "measured vs float64" in exp.header_text and exp.target == "delta-f32"
    # the dense check finds none of these goals exceeded between the grid's points (the older
    # in-band excess row reaches 0.5006 dB against 0.5 there: reported in design.json, not ours)
    from dualdob.tuning.problem import dense_check

    exceeded = dense_check(default_run.ctx, r.theta, r.x, r.y)["exceeded"]
    assert not [k for k in exceeded if k.startswith(("disk_margin", "acc_only", "small_gain_cfp_cfa_off"))], exceeded
    # the notch box follows from the band and the target: delta-f32 holds every notch, so it is
    # the band's; the cmsis-f32 target clips it where the direct forms stop holding the notch
    assert default_run.ctx.bounds["f_fa_hz"][0] == pytest.approx(1.0)
    assert 4.0 < context_for(platform, TuneSpec(firmware_format="cmsis-f32")).bounds["f_fa_hz"][0] < 12.0
    # near the band average without a firmware goal (-14.85 dB, docs/goals.md)
    assert r.evaluation.band_average_db < -14.0


def test_explicit_disk_goal_that_three_loops_miss_is_refused(platform, cli, tmp_path):
    with pytest.raises(SpecificationError, match=r"min_disk_pm_deg: even three loops .* 43\.7 deg at v"):
        context_for(platform, TuneSpec(min_disk_pm_deg=50.0))
    out = tmp_path / "design.json"
    r = cli("tune", "--model", "platform", "--min-disk-gm-db", "8", "-o", str(out))
    assert r.returncode == 2 and not out.exists() and r.stderr.count("\n") == 1
    assert "--min-disk-gm-db" in r.stderr and "7.38 dB" in r.stderr


def test_bad_goal_inputs(platform, cli, tmp_path):
    out = tmp_path / "design.json"
    r = cli("tune", "--model", "platform", "--objective", "jitter", "-o", str(out))
    assert r.returncode == 2 and "--disturbance-psd" in r.stderr and not out.exists()
    narrow = tmp_path / "narrow.csv"
    write_psd(narrow, [2.0, 10.0], [1e-4, 1e-4], "base_rate", "(rad/s)^2/Hz")
    r = cli("tune", "--model", "platform", "--disturbance-psd", str(narrow), "-o", str(out))
    assert r.returncode == 2 and "covers 2-10 Hz but --band is 1-20 Hz" in r.stderr and not out.exists()
    r = cli("tune", "--model", "platform", "--acc-only-excess-db", "-1", "-o", str(out))
    assert r.returncode == 2 and "--acc-only-excess-db" in r.stderr


def test_q15_on_the_reference_is_refused_naming_cfa_ga(platform):
    # CFA_GA carries Ga~'s own 6.6 Hz pole pair (radius 0.9971 at 5 kHz): no Cfa makes it q15
    with pytest.raises(SpecificationError, match=r"^firmware_format q15: CFA_GA .*pole radius 0\.997101.*q31"):
        tune_compensators(platform, TuneSpec(firmware_format="q15"), options=RunOptions(starts=1))


def test_jitter_objective_beats_band_and_paper(platform, default_run):
    psd = read_psd(example_psd_path())
    run = tune_compensators(platform, TuneSpec(objective="jitter", disturbance_psd=psd), options=RunOptions(starts=4))
    jt = jitter_budget(platform, run.result.design, psd).total_rad
    band = jitter_budget(platform, default_run.result.design, psd).total_rad
    paper = jitter_budget(platform, platform.design("paper"), psd).total_rad
    assert jt < band and jt < paper
    # and in the multi-rate simulation (the same seeds for every design): the item 5
    from dualdob.app.jittercheck import verify_jitter

    def simulated(design):  # noqa: ANN001, ANN202
        res = verify_jitter(platform, design, psd, seeds=(0, 1, 2, 3), duration_s=20.0)
        return float(np.mean(next(r for r in res.rows if r.structure == "dual_dob").measured_rad))

    sim_jt, sim_band = simulated(run.result.design), simulated(default_run.result.design)
    sim_paper = simulated(platform.design("paper"))
    assert sim_jt < sim_paper and sim_band < sim_paper, (sim_jt, sim_band, sim_paper)
    # with the notch box free (the delta-f32 target) the band design is within 1 % of the jitter
    # optimum in prediction; the simulation's paired per-seed difference of the two measured up
    # to 0.9 %, so the simulated ranking of the two is not resolved: 10x that spread
    assert abs(sim_jt / sim_band - 1) <= 0.09, (sim_jt, sim_band)
    ev = run.result.evaluation
    assert ev.cost_db == pytest.approx(20 * np.log10(jt / jitter_budget(platform, None, psd).total_rad), abs=0.05)
    doc_keys = {"disk_margins", "fallback", "firmware", "jitter"}
    from dualdob.tuning.designio import design_document

    doc = design_document(run.result, run.ctx, run.inputs, platform, {}, None).to_json()
    assert doc_keys <= set(doc) and doc["objective"]["minimised"] == "jitter"
    assert set(doc["jitter"]["budgets"]) == {"three loops", "paper", run.result.design.name}
    json.dumps(doc)
