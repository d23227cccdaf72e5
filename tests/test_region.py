"""The model's confidence region, the measured-FRF rows and the promise table (dualdob/tuning/region.py, promises.py).

Oracles: the ellipsoid's radius from ``scipy.stats.chi2`` and its quadratic form with an
independently inverted covariance; the region's plants against the paper's formula written out
here; the promises checked on plants drawn here (``numpy``'s ``multivariate_normal``, not the
region's sampler) and evaluated by the loops package's closed forms (``loop_response``,
``disk_margins``) on a dense grid of their own, not the tuner's goal rows or grids.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from dualdob.app import api
from dualdob.loops.algebra import Grid, LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.loops.diskmargin import disk_margins
from dualdob.lti import Rational
from dualdob.modelfile import write_model
from dualdob.tuning import RunOptions, TuneSpec
from dualdob.tuning.region import confidence_region, region_grid
from dualdob.tuning.run import tune_compensators

#: The issue's tolerance of a semi-infinite constraint between grid points: 1e-3 dB, or 1e-3
#: of the limit for a ratio.
TOL_DB, TOL_REL = 1e-3, 1e-3


def _ga(Ka: float, wn: float, xi: float, Ta: float) -> Rational:
    """The paper's form, written out: Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))."""
    return Rational(np.array([Ka, 0.0, 0.0]), np.polymul([1 / wn**2, 2 * xi / wn, 1.0], [Ta, 1.0]))


@pytest.fixture(scope="module")
def identified(platform):
    """simulate sweep -> identify on the reference platform (seed 0): a model.json with a covariance."""
    sweep = api.simulate_sweep(platform, seed=0)
    return api.identify(sweep, platform=platform).model


def _inflated(model, k: float):
    """The model with its Ga covariance scaled by k^2 (standard deviations by k)."""
    return replace(model, Ga=replace(model.Ga, covariance=model.Ga.covariance * k**2))


def _without_covariance(model):
    return replace(model, Ga=replace(model.Ga, covariance=None, covariance_params=()))


def _holds(run, plant: Rational) -> dict[str, bool]:
    """Every default constraint of ``run``'s design on ``plant``, from the closed-loop algebra on a dense grid."""
    sp, ctx = run.ctx.spec, run.ctx
    p = run.inputs.platform
    lo, hi = sp.band_hz
    nyq = p.rates.nyquist_hz
    f = np.unique(np.concatenate([frequency_grid(lo, hi, 400), frequency_grid(0.05, 0.999 * nyq, 2500)]))
    b = LoopBlocks.from_platform(p, run.result.design).with_(Ga=plant)
    r = loop_response(b, hz_to_rad(f))
    r0 = loop_response(b.with_(Cfa=Rational.constant(0.0)), hz_to_rad(f))
    inb = (f >= lo) & (f <= hi)
    imp = 20 * np.log10(np.abs(r.Edual / r.E0))
    acc = 20 * np.log10(np.abs(r.Eacc / r.E0))
    att = (b.Ga_model(1j * hz_to_rad(f)).real >= 0) & (f <= hi)
    sg = 1 - sp.small_gain_margin
    out = {"inband_excess": imp[inb].max() <= sp.max_inband_excess_db + TOL_DB,
           "inband_depth": imp[inb].min() >= -sp.max_inband_depth_db - TOL_DB,
           "out_band_tol": imp[~inb].max() <= sp.out_band_tol_db + TOL_DB,
           "peak": 20 * np.log10(np.abs(r.Edual)).max() <= sp.peak_db + TOL_DB,
           "small_gain_cfp_model": r.small_gain_p.max() <= sg * (1 + TOL_REL),
           "small_gain_cfa_model": r.small_gain_a.max() <= sg * (1 + TOL_REL),
           "acc_dob_attainable": np.abs(r.Da[att]).max() <= sp.acc_dob_limit * (1 + TOL_REL),
           "acc_only_excess": acc[inb].max() <= sp.acc_only_excess_db + TOL_DB,
           "small_gain_cfp_cfa_off": r0.small_gain_p.max() <= sg * (1 + TOL_REL)}
    dm = disk_margins(b, f, resp=r)
    for pt, a in sp.disk_alpha(ctx.alpha_three).items():
        out[f"disk_margin_{pt}"] = dm.points[pt].alpha >= a * (1 - TOL_REL)
    return out


def _shares(run, model, n: int = 200, seed: int = 7) -> dict[str, float]:
    """The share of ``n`` plants drawn from ``model``'s Ga covariance on which each constraint holds."""
    ga = model.Ga
    mean = np.array([ga.params[k].value for k in ga.covariance_params])
    P = np.random.default_rng(seed).multivariate_normal(mean, ga.covariance, size=n)
    rows = []
    for p in P:
        v = dict(zip(ga.covariance_params, p))
        rows.append(_holds(run, _ga(v["Ka"], v["wn"], v["xi"], v["Ta"])))
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def test_region_vertices_on_the_ellipsoid(identified):
    reg = confidence_region(identified.Ga)
    C = identified.Ga.covariance
    k = C.shape[0]
    # the same chi2 quantile: measured equal; 1e-12 allows its evaluation order only
    assert reg.radius == pytest.approx(np.sqrt(chi2.ppf(0.95, k)), rel=1e-12)
    Ci = np.linalg.inv(C)
    for p in reg.vertices:
        d = p[reg.free] - reg.p0[reg.free]
        # the quadratic form of an inverted 4x4 of condition ~1e6: 1e-6 relative is ~1e4 x its rounding
        assert d @ Ci @ d == pytest.approx(reg.radius**2, rel=1e-6)
    assert reg.n_plants == 2 * k
    # each plant is the paper's form at its vertex
    s = 1j * hz_to_rad(np.array([1.0, 6.6, 40.0, 300.0]))
    R = reg.response_ratio(reg.vertices[:1], s)[0]
    v = dict(zip(reg.names, reg.vertices[0]))
    v0 = dict(zip(reg.names, reg.p0))
    want = _ga(v["Ka"], v["wn"], v["xi"], v["Ta"])(s) / _ga(v0["Ka"], v0["wn"], v0["xi"], v0["Ta"])(s)
    # the same form evaluated twice: measured equal at every vertex; 1e-12 allows the evaluation order
    assert np.allclose(R, want, rtol=1e-12)


def test_region_grid_is_each_plant_built_alone(platform, identified):
    """The stacked grid of the region's plants equals Grid.build of each plant with its own Ga
    (every block evaluated again), plant after plant: exactly, the same operations on the same floats."""
    reg = confidence_region(identified.Ga)
    blocks = LoopBlocks.from_platform(platform)
    w = hz_to_rad(np.geomspace(0.5, 2000.0, 37))
    G = region_grid(blocks, reg, w)
    G0 = Grid.build(blocks, w)
    R = reg.response_ratio(reg.vertices, 1j * w)
    for i, r in enumerate(R):
        one = Grid.build(blocks, w, G0.Ga * r)
        for k in Grid.__dataclass_fields__:
            assert np.array_equal(getattr(G, k)[i * len(w):(i + 1) * len(w)], getattr(one, k)), k


def test_promises_hold_on_drawn_plants_and_true_plant(platform, identified):
    """On 200 plants drawn from the identified covariance every default constraint holds on >= 95 %,
    and the design's worst in-band excess on the simulated platform's true plant is within its bound."""
    run = tune_compensators(platform, TuneSpec(), identified, RunOptions(certificate="kkt"))
    assert run.ctx.confidence is not None and len(run.ctx.region) == 8
    shares = _shares(run, identified)
    assert min(shares.values()) >= 0.95, shares
    true = _holds(run, platform.Ga)
    assert true["inband_excess"]


def test_region_rows_are_what_keeps_the_promises(platform, identified):
    """With the covariance widened 30x (Ka +-4.7 % at the 95 % extremes) the box's design breaks a
    promise on more than 5 % of the drawn plants and the region's design keeps every one."""
    wide = _inflated(identified, 30.0)
    opts = RunOptions(certificate="kkt")
    box = tune_compensators(platform, TuneSpec(), _without_covariance(wide), opts)
    assert box.ctx.confidence is None and not box.ctx.region
    reg = tune_compensators(platform, TuneSpec(), wide, opts)
    s_box, s_reg = _shares(box, wide), _shares(reg, wide)
    assert min(s_box.values()) < 0.95, s_box
    assert min(s_reg.values()) >= 0.95, s_reg


def test_promise_table_in_design_json(platform, identified, tmp_path):
    """design.json carries one promise per plant row with the four plant sets; the region cell's
    share is that of the drawn plants, the measured cell is the row on the FRF lines."""
    tuned = api.tune(identified, platform=platform, path=tmp_path / "d.json", options=RunOptions(starts=2, certificate="kkt"))
    doc = json.loads((tmp_path / "d.json").read_text())
    assert doc["robust_set"]["kind"] == "confidence region" and doc["robust_set"]["n_plants"] == 8
    ids = [p["constraint"] for p in doc["promises"]]
    assert ids[:4] == ["inband_excess", "inband_depth", "out_band_tol", "peak"]
    cells = {c["plant"]: c for c in doc["promises"][0]["cells"]}
    assert set(cells) == {"model", "dense", "measured", "region"}
    assert cells["region"]["n_plants"] == 200 and 0.95 <= cells["region"]["share"] <= 1.0
    # the measured cell: the in-band excess at the in-band FRF lines, the lines' Ga in the closed forms
    fr = identified.Ga.frf
    inb = (fr.freq_hz >= 1.0) & (fr.freq_hz <= 20.0)
    r = loop_response(LoopBlocks.from_platform(tuned.run.inputs.platform, tuned.run.result.design),
                      hz_to_rad(fr.freq_hz[inb]), Ga_frf=fr.H[inb])
    # the same closed forms on the same lines: measured 2.7e-15 dB; 1e-9 dB is far above round-off.
    # The model cell is the constraint's own value, copied: exact
    assert cells["measured"]["value"] == pytest.approx(np.max(20 * np.log10(np.abs(r.Edual / r.E0))), abs=1e-9)
    # the depth floor's measured cell: the deepest in-band line (abs=1e-9 dB as above: the same
    # floats through two implementations of the loop algebra, ~1e5 x their rounding)
    depth = {c["plant"]: c for c in doc["promises"][1]["cells"]}
    assert depth["measured"]["value"] == pytest.approx(np.max(20 * np.log10(np.abs(r.E0 / r.Edual))), abs=1e-9)
    assert cells["model"]["value"] == pytest.approx(doc["constraints"]["in-band excess [dB]"]["value"], abs=0)


def _tune_cli(cli, tmp_path, model) -> tuple:
    mp = tmp_path / "model.json"
    write_model(mp, model)
    out = tmp_path / "design.json"
    res = cli("tune", "--band", "1-20Hz", "--model", str(mp), "-o", str(out), "--starts", "1", "--certificate", "kkt")
    return res, out


def test_no_covariance_tunes_with_the_box_and_says_so(cli, tmp_path, identified):
    res, out = _tune_cli(cli, tmp_path, _without_covariance(identified))
    assert res.returncode == 0, res.stderr
    line = [x for x in (res.stdout + res.stderr).splitlines() if x.startswith("robust set:")]
    assert len(line) == 1 and "fixed box" in line[0] and "has no covariance" in line[0]
    assert json.loads(out.read_text())["robust_set"]["kind"] == "box"


@pytest.mark.parametrize("bad, words", [
    ("not_psd", "not positive semi-definite"),
    ("shape", "matrix of shape"),
    ("lines", "outside the band of the fit"),
])
def test_bad_covariance_or_lines_refused(cli, tmp_path, identified, bad, words):
    ga = identified.Ga
    if bad == "not_psd":
        C = ga.covariance.copy()
        sd = np.sqrt(np.diag(C))
        C[0, 1] = C[1, 0] = 1.5 * sd[0] * sd[1]      # a correlation of 1.5
        ga = replace(ga, covariance=C)
    elif bad == "shape":
        ga = replace(ga, covariance=ga.covariance[:3, :3])
    else:
        ga = replace(ga, quality={**dict(ga.quality), "fit_band_hz": [1.0, 100.0]})
    res, out = _tune_cli(cli, tmp_path, replace(identified, Ga=ga))
    assert res.returncode == 2
    err = [x for x in res.stderr.splitlines() if x.strip()]
    assert len(err) == 1 and words in err[0] and "Traceback" not in res.stderr, res.stderr
    assert not out.exists()


def test_certificate_agrees_as_multiplier_sets_on_the_region(platform, identified):
    """With the region's rows (the model's rows again on plants 0.2 % away) the active gradients are
    nearly parallel and the multipliers not unique: the cone duals must then still satisfy the exact
    problem's stationarity. Oracle: the same residual function reproduces the KKT certificate's own
    nnls residual for the KKT multipliers, and is far from zero without multipliers."""
    from dualdob.tuning.conecert import AGREE_RTOL, _cone_stationarity

    run = tune_compensators(platform, TuneSpec(), identified, RunOptions())
    r = run.result
    cone, kkt = r.inner.cone, r.inner.kkt
    ag = cone.agreement
    assert ag["agree"] and ag["agree_by"] in ("rows", "stationarity")
    assert ag["cone_stationarity_residual"] <= AGREE_RTOL
    ctx = r.ctx
    n_rows = sum(len(q.pts) for q in ctx.goals.imposed_rows)
    lam = np.zeros(n_rows)
    ki = kkt.row_index < n_rows
    lam[kkt.row_index[ki]] = kkt.row_multiplier[ki]
    # nnls's residual and this function's differ by float64 round-off of the same least squares
    assert _cone_stationarity(ctx, r.theta, r.x, r.y, lam, n_rows) == pytest.approx(kkt.residual, abs=1e-9)
    assert _cone_stationarity(ctx, r.theta, r.x, r.y, np.zeros(n_rows), n_rows) > 10 * AGREE_RTOL
