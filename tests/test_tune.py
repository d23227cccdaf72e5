"""Tests of the tuner: algebra oracles, quality, optimality, robustness, CLI errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dualdob.cli.main import cli
from dualdob.constraints import by_label
from dualdob.designfile import load_design
from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.loops.noise import noise_budget
from dualdob.modelfile import write_model
from dualdob.platform import Design
from dualdob.tuning import (
    FixedOrderFamily,
    PaperFamily,
    RunOptions,
    Theta,
    TuneSpec,
    check_stability,
    evaluate,
    ga_form_params,
    paper_metrics,
    synthetic_model_file,
    tune_compensators,
)
from dualdob.tuning.problem import TuneContext
from dualdob.tuning.run import context_for

from .conftest import ga_form

PAPER_AVG_DB = -2.689  # reference-platform figure of the paper's design (PREAMBLE, test_loops)
# the margin, fallback and firmware goals off: the tuner's figures without them (tests/test_goals_defaults.py tests the defaults)
GOALS_OFF = dict(min_disk_gm_db=0.0, min_disk_pm_deg=0.0, acc_only_excess_db=float("inf"), firmware_format="none")
RELAXED = dict(max_inband_excess_db=6.0, acc_dob_limit=1.6, **GOALS_OFF)
# the paper's design is also feasible with the robust-set rows; (a) is met only without them (see docs/tuning.md)
NO_ROBUST = dict(robust_ka=0.0, robust_wn=0.0, robust_xi=0.0, robust_latency_frames=0)


def _batch(ctx, th, X, Y):
    """Cost [dB] and worst violation (each goal in its unit) of many candidates at once, straight
    from the kernel's (K, m) loop quantities and the goal rows (a second path to evaluate())."""
    gs = ctx.goals
    t = gs.terms(ctx.family, th, X, Y)
    cost = gs.objective.values_db(t).mean(axis=0)
    viol = np.zeros(len(X))
    for r in gs.imposed_rows:
        viol = np.maximum(viol, np.max(r.value(t) - r.limit[:, None], axis=0))
    return cost, viol


def _ctx(platform, spec, fam):
    blocks = LoopBlocks.from_platform(platform, None)
    return TuneContext.build(blocks, spec, fam, platform.rates.nyquist_hz)


@pytest.fixture(scope="module")
def runs(platform):
    """Tuned designs shared by several tests (small budgets keep the suite fast)."""
    return {
        "paper": tune_compensators(platform, TuneSpec(family="paper", **GOALS_OFF), options=RunOptions(starts=4)),
        "fixed": tune_compensators(platform, TuneSpec(family="fixed-order", order=3, **GOALS_OFF), options=RunOptions(starts=4)),
        "paper_relaxed": tune_compensators(platform, TuneSpec(family="paper", **RELAXED), options=RunOptions(starts=4)),
        "fixed_relaxed": tune_compensators(platform, TuneSpec(family="fixed-order", order=3, **RELAXED, **NO_ROBUST),
                                       options=RunOptions(starts=4)),
    }


# ----------------------------------------------------------------------------- algebra oracles
@pytest.mark.parametrize("Ka,wn,xi,Ta", [(3.439 / 1720, 41.3, 0.35, 0.00035), (0.004, 80.0, 0.1, 0.001),
                                          (0.001, 20.0, 0.6, 0.0002)])
def test_ga_form_params_roundtrip(Ka, wn, xi, Ta):
    got = ga_form_params(ga_form(Ka, wn, xi, Ta))
    # measured over the three cases: Ka 9.4e-7 relative, wn, xi, Ta at most 1.4e-15; the
    # tolerances are 10x and > 1e5x those
    assert got["Ka"] == pytest.approx(Ka, rel=1e-5)
    assert got["wn"] == pytest.approx(wn, rel=1e-9)
    assert got["xi"] == pytest.approx(xi, rel=1e-9)
    assert got["Ta"] == pytest.approx(Ta, rel=1e-9)


def test_paper_family_reproduces_eqs_39_40(platform):
    d = platform.design("paper")
    fam = PaperFamily(platform.Ga_model)
    th, x, y = fam.from_paper(d.Cfa, d.Cfp)
    s = 2j * np.pi * np.geomspace(0.1, 1000, 50)
    # Ta comes from the factored model (1/2856.68 s vs the paper's 6.3/18000 = 0.00035 s)
    np.testing.assert_allclose(fam.cfa(th, x)(s), d.Cfa(s), rtol=1e-3)
    np.testing.assert_allclose(fam.cfp(th, y)(s), d.Cfp(s), rtol=1e-9)
    # Eq. 40: Kp = 0.4, T2 = 0.0193
    assert 1 - y[0] == pytest.approx(0.4) and th.T2_s == pytest.approx(0.0193)


def test_fixed_order_contains_paper_family(platform):
    pf, ff = PaperFamily(platform.Ga_model), FixedOrderFamily(platform.Ga_model, 4)
    th = Theta(30.0, 0.8, 0.02)
    x, y = np.array([1.3]), np.array([0.55])
    xf, yf = ff.from_paper_coeffs(th, x, y)
    s = 2j * np.pi * np.geomspace(0.1, 1000, 50)
    # the fixed-order family has extra poles at 250 Hz, cancelled by numerator factors
    np.testing.assert_allclose(ff.cfa(th, xf)(s), pf.cfa(th, x)(s), rtol=1e-8)
    np.testing.assert_allclose(ff.cfp(th, yf)(s), pf.cfp(th, y)(s), rtol=1e-8)


@pytest.mark.parametrize("order", [3, 4, 5])
def test_raise_order_is_the_same_design(platform, order):
    """Order N embeds exactly in order N + 1 (the tuner chains its searches that way)."""
    ff = FixedOrderFamily(platform.Ga_model, order)
    rng = np.random.default_rng(order)
    th = Theta(12.0, 0.3, 0.015)
    x, y = rng.uniform(-1, 1, ff.nx), rng.uniform(-1, 1, ff.ny)
    fr = ff.raised()
    xr, yr = ff.raise_order(th, x, y)
    assert (fr.order, len(xr), len(yr)) == (order + 1, fr.nx, fr.ny)
    s = 2j * np.pi * np.geomspace(0.1, 1000, 50)
    # an exact embedding, equal up to round-off: measured at most 1.4e-15 relative; 1e-9 is far
    # above that and far below a design that changed
    np.testing.assert_allclose(fr.cfa(th, xr)(s), ff.cfa(th, x)(s), rtol=1e-9)
    np.testing.assert_allclose(fr.cfp(th, yr)(s), ff.cfp(th, y)(s), rtol=1e-9)
    np.testing.assert_allclose(fr.cfa_resp(th, s) @ xr, ff.cfa_resp(th, s) @ x, rtol=1e-9)


@pytest.mark.parametrize("which", ["paper", "fixed"])
def test_evaluate_matches_loop_algebra(platform, mismatched, runs, which):
    """The tuner's own evaluation == loops.algebra.loop_response on the returned Design."""
    r = runs[which].result
    ctx = runs[which].ctx
    resp = loop_response(LoopBlocks.from_platform(platform, r.design), ctx.band.w)
    imp = 20 * np.log10(np.abs(resp.Edual / resp.E0))
    assert r.evaluation.cost_db == pytest.approx(float(np.mean(imp)), abs=1e-5)  # polynomial round-off
    assert r.evaluation.worst_inband_db == pytest.approx(float(np.max(imp)), abs=1e-5)
    wide = loop_response(LoopBlocks.from_platform(platform, r.design), ctx.wide.w)
    sg = r.evaluation.values["small_gain_cfp_model"]["value"]
    assert sg == pytest.approx(float(np.max(wide.small_gain_p)), rel=1e-5)
    # and the batch path (kernel on (K, m) arrays) agrees with the scalar one
    c, v = _batch(ctx, r.theta, r.x[None, :], r.y[None, :])
    assert c[0] == pytest.approx(r.evaluation.cost_db, abs=1e-9)
    assert v[0] <= 1e-6       # within the search's safety margin (dualdob/tuning/search.py)


# ----------------------------------------------------------------------------- quality (a)-(c)
def test_paper_design_reference_figures(platform):
    fam = PaperFamily(platform.Ga_model)
    d = platform.design("paper")
    ev = evaluate(_ctx(platform, TuneSpec(), fam), *fam.from_paper(d.Cfa, d.Cfp))
    # the quoted figures (-2.689 dB, +5.19 dB: 3 and 2 decimals): measured 9.3e-5 and 4.4e-3 dB off,
    # inside half a unit of their last digit; 0.01 / 0.02 dB hold that rounding with room
    assert ev.cost_db == pytest.approx(PAPER_AVG_DB, abs=0.01)
    assert ev.worst_inband_db == pytest.approx(5.19, abs=0.02)
    assert not ev.feasible  # the default spec refuses the paper's +5.19 dB excess
    ev2 = evaluate(_ctx(platform, TuneSpec(**RELAXED), fam), *fam.from_paper(d.Cfa, d.Cfp))
    assert ev2.feasible


def test_relaxed_beats_paper_by_3db(platform, runs):
    # with the robust-set rows kept, the paper family still gains >= 1 dB over the paper's design
    assert runs["paper_relaxed"].result.evaluation.cost_db <= PAPER_AVG_DB - 1.0
    # without them (relaxed further), the fixed-order family gains >= 3 dB
    assert runs["fixed_relaxed"].result.evaluation.cost_db <= PAPER_AVG_DB - 3.0
    for k in ("paper_relaxed", "fixed_relaxed"):
        assert runs[k].result.evaluation.feasible
        assert paper_metrics(runs[k], platform)["feasible_under_spec"]


def test_defaults_at_least_as_good_as_paper(runs):
    f = runs["fixed"].result.evaluation
    assert f.cost_db <= PAPER_AVG_DB
    for k in ("paper", "fixed"):
        ev = runs[k].result.evaluation
        assert ev.feasible
        assert ev.worst_inband_db <= 0.5 + 1e-6
        assert ev.values["acc_dob_attainable"]["value"] <= 1.0 + 1e-6
    # the paper family alone does at least as well as the (infeasible) paper design
    assert runs["paper"].result.evaluation.cost_db <= PAPER_AVG_DB


def test_noise_bound_holds_and_costs_rejection(platform):
    """--max-noise-increase-db: the tuned design's white-noise LOS RMS (4000-point budget) is
    within the bound, and bounding it costs some rejection."""
    free = tune_compensators(platform, TuneSpec(**GOALS_OFF), options=RunOptions(starts=2)).result
    run = tune_compensators(platform, TuneSpec(max_noise_increase_db=0.0, **GOALS_OFF), options=RunOptions(starts=2))
    ev = run.result.evaluation
    # -1e-6: the safety margin the search imposes its rows with (dualdob/tuning/search.py), so a
    # design the search returns is at most that far past a bound
    assert ev.feasible and ev.values["noise_increase"]["margin"] >= -1e-6
    ratio = noise_budget(platform, run.result.design).rms_rad / noise_budget(platform, None).rms_rad
    assert 20 * np.log10(ratio) <= 0.0      # the 1e-3 dB back-off covers the coarse grid
    free_ratio = noise_budget(platform, free.design).rms_rad / noise_budget(platform, None).rms_rad
    assert 20 * np.log10(free_ratio) > 0.5            # unbounded, the tuner buys rejection with noise
    assert free.evaluation.cost_db < ev.cost_db < PAPER_AVG_DB - 3.0
    # the noise budget is an integral goal without a cone form: the cone certificate names it,
    # and where it is active (here) says that the duals cannot certify it instead of agreeing
    cone = run.result.inner.cone
    assert cone.no_cone_form == ["LOS noise increase [dB]"]
    kkt_goals = {a["constraint"] for a in run.result.inner.kkt.active}
    if "LOS noise increase [dB]" in kkt_goals:
        assert cone.agreement["active_without_cone_form"] == ["LOS noise increase [dB]"]
        assert not cone.agreement["agree"] and "not comparable" in run.result.inner.status
        assert any("without a cone form" in w for w in run.warnings)


def test_paper_family_on_identified_model(platform):
    """(b) for the paper family on a model identified from noisy data (model + measured FRF):
    at least as good as the paper's design on the same model and grids."""
    run = tune_compensators(platform, TuneSpec(family="paper"), synthetic_model_file(platform, seed=1), options=RunOptions(starts=4))
    ev = run.result.evaluation
    assert ev.feasible and ev.worst_inband_db <= 0.5 + 1e-6
    pm = paper_metrics(run, platform)
    assert ev.cost_db <= pm["band_average_db"], (ev.cost_db, pm["band_average_db"])
    # the robust set carries its own (smaller) margin: its rows are bounded by 1 - 0.2
    assert ev.values["small_gain_cfp_robust"]["limit"] == pytest.approx(0.8)
    assert ev.values["small_gain_cfp_model"]["limit"] == pytest.approx(0.5)


@pytest.mark.parametrize("which", ["x", "y", "xy"])
def test_working_set_cone_step_equals_full_program(platform, which):
    """A cone program on the working set (rows near their bounds, the rest re-checked) gives
    the step of the program with every row."""
    import dualdob.tuning.cone as cone
    from dualdob.tuning.screen import screen_paper_family

    ctx = context_for(platform, TuneSpec(family="fixed-order", **GOALS_OFF))
    st = screen_paper_family(ctx)[0]       # a feasible point
    th = st.theta
    x, y = ctx.family.from_paper_coeffs(th, st.x, st.y)
    assert evaluate(ctx, th, x, y).feasible
    ws = cone.block_step(ctx, th, which, x, y, radius=0.3 if which == "xy" else None)
    assert ws.working_set < ws.rows_total
    cap, ratio = cone.ROW_CAP, cone.WS_RATIO
    try:
        cone.ROW_CAP, cone.WS_RATIO = 10 ** 6, 0.0
        full = cone.block_step(ctx, th, which, x, y, radius=0.3 if which == "xy" else None)
    finally:
        cone.ROW_CAP, cone.WS_RATIO = cap, ratio
    assert full.working_set == full.rows_total
    assert ws.ok and full.ok
    # the same optimal value (the joint program's minimiser need not be unique), and the
    # working-set answer satisfies every row of the full program
    assert ws.objective == pytest.approx(full.objective, rel=1e-5), (ws.status, full.status)
    assert np.all(cone.row_ratio(full.rows, ws.z) <= 1 + 1e-7)
    if which != "xy":
        np.testing.assert_allclose(ws.z, full.z, rtol=1e-4, atol=1e-6)


def test_close_to_brute_force(platform, runs):
    """Dense brute force of the paper family (coarse theta grid, dense linear grid) vs the tuner.

    ``best`` is the cheapest feasible candidate of the whole grid. Every candidate's cost is
    computed (on the objective's points alone: ``GoalSet.restrict`` with no rows); the rows are
    then evaluated in order of cost until a feasible candidate is found, and no candidate left
    unchecked costs less than it (each costs more than ``best + 1e-9`` dB). That is the minimum
    over the feasible candidates of every candidate checked, without the rows of the ~92 % that
    cost more."""
    ctx = runs["paper"].ctx
    X, Y = np.meshgrid(np.linspace(0.0, 4.0, 41), np.linspace(0.0, 1.0, 26))
    Xc, Yc = X.ravel()[:, None], Y.ravel()[:, None]
    thetas = [Theta(f, xi, T2) for f in np.geomspace(5.0, 80.0, 7) for xi in (0.5, 1.0, 2.0, 3.0)
              for T2 in np.geomspace(0.005, 0.05, 5)]
    band = ctx.goals.restrict(np.zeros(0, int))
    cost = np.array([band.objective.values_db(band.terms(ctx.family, th, Xc, Yc)).mean(axis=0) for th in thetas])
    order = np.argsort(cost, axis=None, kind="stable")
    best, k = np.inf, 0
    while k < order.size and cost.flat[order[k]] <= best + 1e-9:
        chunk = order[k:k + 512]
        k += 512
        i, j = np.unravel_index(chunk[cost.flat[chunk] <= best + 1e-9], cost.shape)
        for ti in np.unique(i):
            c, v = _batch(ctx, thetas[ti], Xc[j[i == ti]], Yc[j[i == ti]])
            # the same cost on the full grid: the same operations at the same points (rounding at
            # most 1e-12 dB here, far below the 1e-9 dB the stopping rule leaves)
            np.testing.assert_allclose(c, cost[ti, j[i == ti]], rtol=0, atol=1e-12)
            # feasible as the report counts it: an active row is left on its boundary up to
            # rounding (margins of -1e-9, dualdob/app/report.py)
            ok = v <= 1e-9
            if ok.any():
                best = min(best, float(c[ok].min()))
    assert np.isfinite(best)
    assert runs["paper"].result.evaluation.cost_db <= best + 0.2


# ----------------------------------------------------------------------------- (e) optimality
@pytest.mark.parametrize("which", ["paper", "fixed"])
def test_feasibility_and_first_order(runs, which):
    r = runs[which].result
    k = r.kkt
    # -1e-6: the safety margin the search imposes its rows with (dualdob/tuning/search.py), so a
    # design the search returns is at most that far past a bound
    assert k["primal_feasible"] and k["worst_margin"] >= -1e-6
    assert k["first_order_ok"], k["improving_feasible_perturbations"]
    # the exact problem's KKT multipliers: stationarity holds on the active rows and bounds
    assert r.inner.kkt is not None and k["stationarity_residual"] <= 1e-3
    assert r.active and all(a["max_dual"] > 0 for a in r.active)
    # independent perturbation of the nonlinear parameters with the linear part fixed
    ctx = runs[which].ctx
    for key in ("f_fa_hz", "xi_fa", "T2_s"):
        for fac in (0.98, 1.02):
            d = r.theta.to_dict()
            d[key] *= fac
            ev = evaluate(ctx, Theta(**d), r.x, r.y)
            assert not (ev.feasible and ev.cost_db < r.evaluation.cost_db - 0.05)
    # an active constraint exists (the optimum is constrained) and its margin is ~0
    assert r.active
    margins = [v["margin"] for v in r.evaluation.values.values() if v.get("margin") is not None]
    assert min(margins) < 1e-3


# ----------------------------------------------------------------------------- (d) robustness
def test_monte_carlo_stability(platform, runs):
    """Tuned on the nominal model; stable for every perturbed plant (small set here, 200+ in the bench)."""
    r = runs["fixed"].result
    rng = np.random.default_rng(5)
    f0 = ga_form_params(platform.Ga)
    worst = -np.inf
    for _ in range(12):
        Ka = f0["Ka"] * rng.uniform(0.8, 1.2)
        wn = f0["wn"] * rng.uniform(0.9, 1.1)
        xi = f0["xi"] * rng.uniform(0.7, 1.3)
        lat = platform.rates.ccd_latency_frames + int(rng.integers(-1, 2))
        from dataclasses import replace
        p2 = platform.with_changes(Ga=ga_form(Ka, wn, xi, f0["Ta"]),
                                   rates=replace(platform.rates, ccd_latency_frames=lat))
        ok, detail = check_stability(p2, r.design)
        assert ok, detail
        resp = loop_response(LoopBlocks.from_platform(p2, r.design), hz_to_rad(np.geomspace(1, 20, 200)))
        worst = max(worst, float(np.mean(20 * np.log10(np.abs(resp.Edual / resp.E0)))))
    assert worst < 0.0  # still an improvement on average for every sampled plant


@pytest.mark.parametrize("Ka,wn,xi,Ta", [(0.004, 60.0, 0.2, 0.0005), (0.0015, 30.0, 0.5, 0.0002)])
def test_other_plants(platform, Ka, wn, xi, Ta):
    """Tune on other plants via a synthetic model.json (model + noisy measured FRF)."""
    mf = synthetic_model_file(platform, Ka=Ka, wn=wn, xi=xi, Ta=Ta, seed=3)
    run = tune_compensators(platform, TuneSpec(family="paper"), mf, options=RunOptions(starts=3))
    ev = run.result.evaluation
    assert ev.feasible and ev.cost_db < -0.5
    assert "small_gain_cfa_frf" in ev.values and ev.values["small_gain_cfa_frf"]["margin"] >= 0
    assert run.result.stability["stable"]
    ok, _ = check_stability(run.inputs.platform, run.result.design)
    assert ok


# ----------------------------------------------------------------------------- CLI and files
def _run(args, cwd):
    return CliRunner().invoke(cli, args, catch_exceptions=False)


def test_cli_with_model_file_writes_loadable_design(platform, tmp_path):
    mp = tmp_path / "model.json"
    write_model(mp, synthetic_model_file(platform, seed=1))
    out = tmp_path / "design.json"
    png = tmp_path / "rej.png"
    res = _run(["tune", "--band", "1-20Hz", "--model", str(mp), "-o", str(out), "--starts", "1",
                "--plot", str(png), "--json"], tmp_path)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert doc["schema"] == "dualdob.design" and doc["version"] == 1
    assert {"Ga", "Gp", "delay_s"} <= set(doc["models"])
    assert doc["predicted_rejection"]["freq_hz"] == [1.0, 2.0, 3.0, 5.0, 10.0, 15.0, 20.0]
    assert {"notch_freq_hz", "notch_damping", "notch_depth_db"} <= set(doc["Cfa"])
    assert {"lag_corner_hz", "low_freq_attenuation_db"} <= set(doc["Cfp"])
    # -1e-6: the search's safety margin (dualdob/tuning/search.py)
    for v in doc["constraints"].values():
        assert v["margin"] is None or v["margin"] >= -1e-6
    d = load_design(out)
    assert isinstance(d, Design) and d.Ga_model is not None
    # predicted rejection == the loop algebra on the design as loaded back
    p2 = platform.with_changes(Ga=d.Ga_model)
    r = loop_response(LoopBlocks.from_platform(p2, d), hz_to_rad(doc["predicted_rejection"]["freq_hz"]))
    np.testing.assert_allclose(20 * np.log10(np.abs(r.Edual)), doc["predicted_rejection"]["Edual_db"], atol=1e-9)
    assert png.stat().st_size > 1000


@pytest.mark.parametrize("args,needle", [
    (["--band", "20-1Hz"], "--band"),
    (["--band", "5-5Hz"], "--band"),
    (["--band", "1-3000Hz"], "Nyquist"),
    (["--band", "1-20furlong"], "unknown unit"),
    (["--model", "nope/model.json"], "model file not found"),
    (["--family", "paper", "--order", "3"], "--order"),
    (["--peak-db", "-1"], "--peak-db"),
    (["--small-gain-margin", "1.5"], "--small-gain-margin"),
    (["--robust-margin", "-0.1"], "--robust-margin"),
    (["--max-noise-increase-db", "nan"], "--max-noise-increase-db"),
    (["--max-noise-increase-db=-1"], "--max-noise-increase-db"),
    (["--coef-bound", "0"], "--coef-bound"),
    (["--peak-db", "0.5", "--out-band-tol-db", "0"], "relax"),
])
def test_cli_bad_input(tmp_path, capsys, args, needle):
    out = tmp_path / "design.json"
    code, err = _main(["tune", "-o", str(out), "--starts", "1", *(args if "--model" in args else [*args, "--model", "platform"])], capsys)
    assert code == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], err
    assert not out.exists()


def _main(argv, capsys):
    """Run the real entry point (error -> one line + exit 2) in-process."""
    from dualdob.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    return exc.value.code, capsys.readouterr().err


def test_cli_model_of_other_version(platform, tmp_path, capsys):
    mp = tmp_path / "model.json"
    write_model(mp, synthetic_model_file(platform, seed=1))
    doc = json.loads(mp.read_text())
    doc["version"] = 2
    mp.write_text(json.dumps(doc))
    out = tmp_path / "design.json"
    code, err = _main(["tune", "--model", str(mp), "-o", str(out)], capsys)
    assert code == 2 and "version" in err and len(err.strip().splitlines()) == 1 and not out.exists()


# ----------------------------------------------------------------------------- stability seam and search
@pytest.mark.parametrize("kfa,kp,stable", [(1, 1, True), (-1, -3, True), (1, 30, False), (300, 1, False)])
def test_multirate_verdict_agrees_with_continuous(platform, kfa, kp, stable):
    """The seam's verdict (exact multi-rate loop) vs the continuous Pade check on scaled paper designs."""
    from dualdob.lti import Rational

    d = platform.design("paper")
    d2 = Design("scaled", Rational(d.Cfa.num * kfa, d.Cfa.den), Rational(d.Cfp.num * kp, d.Cfp.den))
    ok, det = check_stability(platform, d2)
    assert ok is stable and det["continuous"]["stable"] is stable
    assert (det["spectral_radius"] < 1) is stable
    # a frame-rate eigenvalue of the discrete loop vs the continuous pole: rho ~ exp(max Re * T_ccd)
    if stable:
        rho_c = np.exp(det["continuous"]["max_real_part"] / platform.rates.ccd_hz)
        assert det["spectral_radius"] == pytest.approx(rho_c, rel=1e-3)


def test_cone_certification_duals(platform, runs):
    """The optional cone certification (cvxpy + Clarabel): its programs are optimal with dual
    values, it moves the default design by less than 1e-3 dB (docs/tuning.md), and its active
    rows include those of the KKT certificate."""
    run = tune_compensators(platform, TuneSpec(family="paper"), options=RunOptions(starts=4, certificate="cone-programs"))
    r = run.result
    subs = r.kkt["subproblems"]
    assert any(v["status"] == "optimal" and v["max_row_dual"] is not None for v in subs.values())
    for name, sub in subs.items():
        if sub["status"] not in ("optimal", "optimal_inaccurate"):
            assert r.inner.status.startswith("stopped") and name in r.inner.status
    # measured 1.5e-5 dB between the two certificates' designs; 1e-3 dB is 68x
    assert abs(r.evaluation.cost_db - runs["paper"].result.evaluation.cost_db) < 1e-3
    assert {a["constraint"] for a in runs["paper"].result.active} <= {a["constraint"] for a in r.active}


def test_unstable_design_refused(platform):
    """A check that sees the real multi-rate loop of an over-gained Cfa refuses every candidate."""
    from dualdob.errors import UnstableDesignError
    from dualdob.lti import Rational

    def check(p, d):
        return check_stability(p, Design(d.name, Rational(d.Cfa.num * 300, d.Cfa.den), d.Cfp), continuous=False)

    with pytest.raises(UnstableDesignError, match="spectral radius"):
        from dualdob.tuning.optimize import find_certified_design

        ctx = context_for(platform, TuneSpec(family="paper"))
        find_certified_design(ctx, platform=platform, design_models={}, options=RunOptions(starts=1), check=check)


@pytest.mark.parametrize("fam_name,noise", [("paper", False), ("fixed-order", False), ("fixed-order", True)])
def test_stacked_rows_gradient_and_values(platform, fam_name, noise):
    """The refinement's rows: exact gradient in every coordinate (log theta and the linear
    variables) vs central differences, the worst row vs evaluate()'s margins (same
    constraints, second implementation), and a restricted stack equal to the full one's rows."""
    from dualdob.tuning.search import unpack

    spec = TuneSpec(family=fam_name, max_noise_increase_db=0.5 if noise else float("inf"))
    ctx = context_for(platform, spec)
    st = ctx.goals
    assert (ctx.noise is not None) == noise and st.n_rows == len(st.slsqp(ctx.family, Theta(9, 0.5, 0.01),
                                                                          np.zeros(ctx.family.nx),
                                                                          np.zeros(ctx.family.ny))[1])
    fam = ctx.family
    rng = np.random.default_rng(2)
    th = Theta(17.0, 0.9, 0.015)
    x, y = rng.uniform(0.05, 0.5, fam.nx), rng.uniform(0.05, 0.4, fam.ny)
    J, g, dJ, G = st.slsqp(fam, th, x, y, grad=True)
    v = np.concatenate([np.log([th.f_fa_hz, th.xi_fa, th.T2_s]), x, y])
    assert dJ.shape == (len(v),) and G.shape == (len(g), len(v))
    for i in range(len(v)):
        h = 1e-6
        vp, vm = v.copy(), v.copy()
        vp[i] += h
        vm[i] -= h
        Jp, gp = st.slsqp(fam, *unpack(vp, fam.nx))
        Jm, gm = st.slsqp(fam, *unpack(vm, fam.nx))
        # central differences at h = 1e-6 (truncation ~h^2, round-off ~eps |J| / h = 1e-10): measured
        # at most 0.2 % of these tolerances; a wrong derivative term is O(|dJ|)
        assert dJ[i] == pytest.approx((Jp - Jm) / (2 * h), rel=1e-5, abs=1e-7)
        np.testing.assert_allclose(G[:, i], (gp - gm) / (2 * h), atol=1e-5)
    ev = evaluate(ctx, th, x, y)
    # the same cost by two paths (measured equal; 1e-9 dB allows the summation order), and the
    # feasibility margin of the report (-1e-9)
    assert J == pytest.approx(ev.cost_db, abs=1e-9)
    assert (np.min(g) >= -1e-9) == ev.feasible
    if noise:
        # the noise row against evaluate() and against the 4000-point budget of loops.noise
        nv = ev.values["noise_increase"]
        from dualdob.tuning.problem import NoiseGrid

        assert g[-1] == pytest.approx(1 - 10 ** ((nv["value"] - 0.5 + NoiseGrid.BACKOFF_DB) / 10), abs=1e-12)
        d = Design("t", fam.cfa(th, x), fam.cfp(th, y))
        r = noise_budget(platform, d).rms_rad / noise_budget(platform, None).rms_rad
        # the tuner's noise grid against the 4000-point budget: measured 1.7e-5 dB apart; 5e-3 dB is 300x
        assert nv["value"] == pytest.approx(20 * np.log10(r), abs=5e-3)
    # restriction: a random subset of rows (every kind), on fewer points, gives the same rows
    W = np.sort(np.union1d(rng.choice(len(g), size=len(g) // 5, replace=False), [len(g) - 1]))
    sub = st.restrict(W)
    assert len(sub.grid.w) < len(st.grid.w)
    Js, gs, dJs, Gs = sub.slsqp(fam, th, x, y, grad=True)
    assert Js == J
    # the rows of a restriction are the same rows on a subset of points: measured equal; the atols
    # allow a different evaluation order only
    np.testing.assert_allclose(gs, g[W], rtol=0, atol=1e-14)
    np.testing.assert_allclose(Gs, G[W], rtol=0, atol=1e-12)
    np.testing.assert_allclose(dJs, dJ, rtol=0, atol=1e-14)


@pytest.mark.parametrize("fam_name,order", [("paper", None), ("fixed-order", 3), ("fixed-order", 5)])
def test_family_resp_dlog_exact_vs_differences(platform, fam_name, order):
    """The families' exact d(basis)/d(log theta) against the base class's central differences."""
    from dualdob.tuning.families import Family, make_family

    fam = make_family(fam_name, platform.Ga_model, order)
    s = 1j * 2 * np.pi * np.geomspace(0.05, 2500, 200)
    th = Theta(7.3, 0.4, 0.012)
    # the base class differences with h = 1e-6: round-off eps / h = 2.2e-10, truncation ~h^2;
    # measured at most 5.0e-10 of the peak over the three families, 1e-8 is 20x
    for exact, diff in zip(fam.resp_dlog(th, s), Family.resp_dlog(fam, th, s)):
        assert np.max(np.abs(exact - diff)) <= 1e-8 * np.max(np.abs(diff))


def test_refine_halts_and_restarts_yet_ends_feasible(platform, monkeypatch):
    """SLSQP stops at the first iterate that breaks a row outside its working set and restarts
    before it; the refinement still ends at a point every row (and evaluate) accepts."""
    import dualdob.tuning.search as search
    stops = []

    class Spy(search._Stopped):
        def __init__(self, *a):
            super().__init__(*a)
            stops.append(self.message)

    monkeypatch.setattr(search, "_Stopped", Spy)
    ctx = context_for(platform, TuneSpec())
    th, x, y = PaperFamily(ctx.family.ga_model).from_paper(platform.design("paper").Cfa, platform.design("paper").Cfp)
    xs, ys = ctx.family.from_paper_coeffs(th, x, y)
    r = search.refine(ctx, ctx.goals, th, xs, ys)
    assert stops, "this start is known to leave its first working set"
    ev = evaluate(ctx, r.theta, r.x, r.y)
    # the search's cost and evaluate()'s: measured equal; 1e-9 dB allows the summation order
    assert ev.feasible and r.min_row >= 0 and r.cost_db == pytest.approx(ev.cost_db, abs=1e-9)
    assert r.cost_db < PAPER_AVG_DB


def test_cli_zero_noise_platform_and_box_report(platform, tmp_path):
    """A platform without sensor noise still tunes and prints (no noise ratio to give); the
    coefficient box, when reached, is named with its option."""
    from dualdob.platform import reference_platform_path

    text = reference_platform_path().read_text()
    for key in ("noise_density", "angle_random_walk", "centroid_rms"):
        text = "\n".join(f"{key} = 0.0" if ln.strip().startswith(key) else ln for ln in text.splitlines())
    plat = tmp_path / "quiet.toml"
    plat.write_text(text)
    out = tmp_path / "d.json"
    res = _run(["tune", "--platform", str(plat), "--model", "platform", "-o", str(out), "--starts", "1"], tmp_path)
    assert res.exit_code == 0, res.output
    assert "no white noise" in res.output
    assert json.loads(out.read_text())["predicted_noise"]["increase_db"] is None
    res = _run(["tune", "--model", "platform", "-o", str(out), "--starts", "1", "--coef-bound", "0.5"], tmp_path)
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert any(b["option"] == "coef_bound" for b in doc["optimality"]["at_bounds"])   # the TuneSpec field
    assert "on the search box:" in res.output and "--coef-bound" in res.output



def test_dense_check_against_loop_algebra(platform, runs):
    """The dense re-check of the returned design: its in-band excess is the maximum of the
    loop algebra's 20log10|E_dual/E_0| on the dense points in the band, at least the tuning
    grid's value; design.json carries it."""
    from dualdob.tuning.problem import dense_check

    for k in ("paper", "fixed"):
        r, ctx = runs[k].result, runs[k].ctx
        dc = dense_check(ctx, r.theta, r.x, r.y, n=20000)
        fw = np.logspace(np.log10(0.05), np.log10(0.999 * ctx.nyquist_hz), 20000)
        lo, hi = ctx.spec.band_hz
        f = np.concatenate([fw[(fw >= lo) & (fw <= hi)], ctx.f_band])
        resp = loop_response(LoopBlocks.from_platform(platform, r.design), hz_to_rad(f))
        oracle = float(np.max(20 * np.log10(np.abs(resp.Edual / resp.E0))))
        v = dc["values"]["inband_excess"]["value"]
        # the same grid and closed forms: measured 3.7e-15 dB; 1e-9 dB is far above round-off
        assert v == pytest.approx(oracle, abs=1e-9)
        assert v >= r.evaluation.values["inband_excess"]["value"] - 1e-12
        # exceeded: beyond the limit by more than the tolerance, in dB for a dB row and as a fraction
        # of the limit for a ratio row (the rows here have one limit each)
        from dualdob.constraints import CONSTRAINTS
        from dualdob.tuning.problem import DENSE_TOLERANCE

        def scale(n, e):
            return 1.0 if CONSTRAINTS[n].unit == "dB" else abs(e["limit"])

        assert set(dc["exceeded"]) == {n for n, e in dc["values"].items() if e.get("margin") is not None
                                       and e["margin"] < -dc["tolerance"] * scale(n, e)}
        assert dc["tolerance"] == DENSE_TOLERANCE == 1e-3


# ----------------------------------------------------------------------------- the dual certificate
@pytest.fixture(scope="module")
def other_rates_run():
    """The default goals on a platform with other loop rates (4 kHz fast loops, 200 Hz CCD)."""
    from dualdob.platform import Rates, load_platform

    p = load_platform().with_changes(rates=Rates(fast_hz=4000.0, ccd_hz=200.0, ccd_latency_frames=1))
    return tune_compensators(p, TuneSpec(), options=RunOptions(starts=4))


def _check_cone_vs_kkt(run):
    from dualdob.tuning.conecert import ACTIVE_REL, AGREE_RTOL

    cert = run.result.inner
    cone, kkt = cert.cone, cert.kkt
    assert cone is not None and kkt is not None and cone.status == "optimal"
    # the two multiplier vectors, recomputed here from their rows (not the module's verdict)
    ag = cone.agreement
    assert ag["rows"], "no active row"
    top = max(max(r["cone"], r["kkt"]) for r in ag["rows"])
    for r in ag["rows"]:
        # the same rows are active (above ACTIVE_REL of the largest) in both ...
        assert (r["cone"] >= ACTIVE_REL * top * 0.5) and (r["kkt"] >= ACTIVE_REL * top * 0.5), r
        # ... with the same magnitudes
        assert abs(r["cone"] - r["kkt"]) <= AGREE_RTOL * top, r
    assert ag["same_active"] and ag["agree"]
    # every active row sits at its bound on the exact algebra (a third, independent view)
    vals = run.result.evaluation.values
    for a in cone.active:
        v = vals[by_label(a["constraint"]).id]   # the certificate's rows print the constraint's label
        assert abs(v["margin"]) <= 1e-4 * max(1.0, abs(v["limit"])), a
    # the families' multipliers of design.json's list are those rows'
    assert {a["constraint"] for a in cone.active} == {r["constraint"] for r in ag["rows"]}
    return ag


@pytest.mark.parametrize("which", ["paper", "fixed", "paper_relaxed"])
def test_cone_duals_agree_with_kkt_reference(runs, which):
    """The default certificate on the reference platform: one cone program (cvxpy + Clarabel)
    whose duals, on the exact problem's multiplier scale (dualdob/tuning/conecert.py), name the same
    active rows as the KKT multipliers (scipy nnls) with magnitudes within AGREE_RTOL (5 %) of
    the largest (measured: bench/bench_tune.py, docs/tuning.md)."""
    # the multipliers' stationarity residual (relative): measured 0, 0 and 5.2e-11 for the three
    # cases; 1e-3 is far above them
    assert runs[which].result.inner.kkt.residual <= 1e-3
    _check_cone_vs_kkt(runs[which])


def test_cone_vs_kkt_disagreement_is_reported(runs):
    """Where SLSQP stops short of a KKT point (the relaxed fixed-order spec without the robust
    set: the binding in-band depth row keeps 1.7e-3 dB of slack, more than the KKT tolerance, so
    the nnls certificate finds no active row and a stationarity residual of 1), the two
    certificates cannot agree: the output says so (status, agreement, a DualdobWarning)."""
    run = runs["fixed_relaxed"]
    inner = run.result.inner
    if inner.kkt.residual <= 1e-3:          # the refinement reached a KKT point: then they agree
        _check_cone_vs_kkt(run)
        return
    assert not inner.cone.agreement["agree"] and "DISAGREE" in inner.status
    assert any("disagree" in w for w in run.warnings)


def test_cone_duals_agree_with_kkt_other_platform(other_rates_run):
    _check_cone_vs_kkt(other_rates_run)
    assert other_rates_run.result.inner.cone.no_cone_form == []


def test_kkt_only_certificate_same_design(platform, runs):
    """``RunOptions(certificate="kkt")`` (no cvxpy) returns the very same design: the cone
    program's step is not taken."""
    r = tune_compensators(platform, TuneSpec(family="paper", **GOALS_OFF), options=RunOptions(starts=4, certificate="kkt")).result
    d = runs["paper"].result
    assert r.inner.cone is None and d.inner.cone is not None
    np.testing.assert_array_equal(r.x, d.x)
    np.testing.assert_array_equal(r.y, d.y)
    assert r.evaluation.cost_db == d.evaluation.cost_db


def test_design_json_reports_cone_duals_and_goals_without_cone_form(tmp_path):
    """design.json and the text output carry the cone duals beside the KKT multipliers, and name
    an imposed goal without a cone form (the white-noise budget) instead of dropping it."""
    out = tmp_path / "d.json"
    res = CliRunner().invoke(cli, ["tune", "--band", "1-20Hz", "--model", "platform", "--starts", "2",
                                   "--max-noise-increase-db", "0", "-o", str(out)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    cc = doc["solver"]["cone_certificate"]
    assert cc["status"] == "optimal" and cc["solver"] == "cvxpy + CLARABEL"
    assert cc["no_cone_form"] == ["LOS noise increase [dB]"]
    assert cc["active"] and all(a["kkt_multiplier"] is not None for a in cc["active"])
    assert {a["constraint"] for a in doc["active_constraints"]} == {a["constraint"] for a in cc["active"]}
    assert doc["solver"]["kkt_multipliers"]
    assert "certified by one cone program (cvxpy + CLARABEL" in res.output
    assert "no cone form (KKT multiplier only): LOS noise increase [dB]" in res.output
