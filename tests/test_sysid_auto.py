"""``--ga-form auto`` and ``--gp-form auto``: the rational structures among the candidates, parameters
whose intervals hold 0 passed over, and ``derived`` kept when it fits the velocity data as well."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualdob.lti import Rational
from dualdob.platform import load_platform, reference_platform_path
from dualdob.sweepfile import FRFData
from dualdob.synthetic import relative_noise
from dualdob.sysid.gaform import DERIVED_AS_WELL, fit_ga_form

GIMBAL = reference_platform_path().with_name("gimbal_platform.toml")


def test_auto_reaches_rational_for_a_plant_no_modes_structure_has():
    """A two-mass plant with a right-half-plane zero (a non-collocated sensor): its numerator
    ``(1 - s/z1)(1 + s/z2)`` has a negative s^2 coefficient, which no unit-DC ``Z_i`` of ``modes``
    gives; ``rational:2/2`` does, and auto says why."""
    wp, zp, z1, z2 = 2 * np.pi * 35, 0.04, 2 * np.pi * 80, 2 * np.pi * 15
    g = Rational(50.0 * np.polymul([-1 / z1, 1.0], [1 / z2, 1.0]), np.array([1 / wp**2, 2 * zp / wp, 1.0]))
    f = np.geomspace(2, 200, 60)
    H, v = relative_noise(g.freqresp(2 * np.pi * f), relative_sd=0.005 / np.sqrt(2), seed=3)
    m = fit_ga_form(FRFData(f, H, None, v), form="auto")
    ch = m.quality["form_choice"]
    assert ch["chosen"] == "rational:2/2" and m.quality["ga_form"] == "rational:2/2", ch
    rows = {r["structure"]: r for r in ch["tried"]}
    # modes:1 (same size, tried first) is either not fitted or refused
    failed = " ".join(ch.get("not_fitted", []))
    assert ("modes:1:" in failed) or not rows["modes:1"]["accepted"]
    assert "rational:2/2" in ch["why"]
    # the zeros the fit finds: the RHP one at z1 and the LHP one at -z2; 5 sd of the 0.5 % noise's
    # effect on a zero (measured spread over seeds 0.1-0.3 %) is 2 %
    zeros = np.sort_complex(m.tf.zeros())
    assert zeros[0].real == pytest.approx(-z2, rel=0.02) and zeros[1].real == pytest.approx(z1, rel=0.02)


def test_auto_stops_at_paper_on_a_paper_plant_and_the_rational_is_not_preferred():
    EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
    f = np.geomspace(1, 300, 40)
    H, v = relative_noise(EQ34.freqresp(2 * np.pi * f), relative_sd=0.01 / np.sqrt(2), seed=5)
    m = fit_ga_form(FRFData(f, H, None, v), form="auto")
    assert m.quality["form_choice"]["chosen"] == "paper"


def test_spanning_zero_passes_over_an_over_parameterised_rational():
    """rational:3/2 on a paper plant (b1 = b0 = 0 in truth), tried before the paper's form written as
    modes:0+spring+lag, is accepted and within the noise, but its b0, b1 intervals hold 0: the search
    goes on and keeps the paper form, saying which structure it passed over and why."""
    EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
    f = np.geomspace(1, 300, 40)
    H, v = relative_noise(EQ34.freqresp(2 * np.pi * f), relative_sd=0.01 / np.sqrt(2), seed=5)
    m = fit_ga_form(FRFData(f, H, None, v), form="auto", candidates=("rational:3/2", "modes:0+spring+lag"))
    ch = m.quality["form_choice"]
    rows = {r["structure"]: r for r in ch["tried"]}
    assert rows["rational:3/2"]["accepted"] and rows["rational:3/2"]["spanning_zero"] == ["b0", "b1"]
    assert ch["chosen"] == "modes:0+spring+lag" and "intervals hold 0: rational:3/2 (b0, b1)" in ch["why"]


def test_gimbal_gp_auto_prefers_derived_when_it_fits_as_well(gimbal_identified):
    # `identify sweep.h5 --platform gimbal_platform.toml --ga-form auto` on the gimbal's simulated
    # sweep: the session's run of that command (tests/conftest.py)
    out, r = gimbal_identified.model, gimbal_identified.identify
    assert r.returncode == 0, r.stderr
    gp = json.loads(out.read_text())["Gp"]
    ch = gp["quality"]["form_choice"]
    rows = {row["structure"]: row for row in ch["tried"]}
    assert ch["chosen"] == "derived" and gp["quality"]["gp_form"] == "derived"
    best = min((row for s, row in rows.items() if s != "derived" and row["accepted"]), key=lambda x: x["median_rel_error"])
    assert rows["derived"]["median_rel_error"] <= DERIVED_AS_WELL * best["median_rel_error"]
    assert "fits the velocity data as well" in ch["why"] and "derived" in r.stdout
    # the rational fits with coefficients whose intervals hold 0 are named as passed over
    assert rows["rational:5/3"]["spanning_zero"] and "rational:5/3" in ch["why"]
    # the derived Gp~ is the velocity-loop algebra of the fitted Ga~ and the platform's Ca, Cv
    from dualdob.modelfile import load_model
    from dualdob.velocity import derived_gp

    P = load_platform(GIMBAL)
    mf = load_model(out)
    w = 2 * np.pi * np.geomspace(1, 40, 20)
    # the same formula on the model file's Ga: measured equal; 1e-9 allows the file's rounding
    assert np.allclose(mf.Gp.tf.freqresp(w), derived_gp(mf.Ga.tf, P.Ca, P.Cv).freqresp(w), rtol=1e-9)



def test_docs_list_the_auto_candidates():
    from pathlib import Path

    from dualdob.sysid.gaform import AUTO_CANDIDATES
    from dualdob.sysid.gpform import GP_AUTO_CANDIDATES

    text = " ".join((Path(__file__).resolve().parents[1] / "docs" / "identification.md").read_text().split())
    assert f"`gaform.AUTO_CANDIDATES`: `{', '.join(AUTO_CANDIDATES)}`" in text
    assert f"`gpform.GP_AUTO_CANDIDATES`: `{', '.join(GP_AUTO_CANDIDATES)}`" in text


@pytest.fixture(scope="module")
def velocity_record(tmp_path_factory):
    """The velocity experiment of docs/experiment.md, step 7 (a 29-line multisine, 8 periods, on the
    reference platform's simulated rig, seed 2)."""
    from dualdob.sweepfile import read_sweep

    from .conftest import run_cli_inprocess

    d = tmp_path_factory.mktemp("velocity")
    for args in (("excite", "--experiment", "velocity", "--band", "1-100Hz", "--df", "1Hz", "--lines", "log:40",
                  "--periods", "8", "--amplitude", "0.5", "-o", "vel", "--formats", "h5"),
                 ("simulate", "sweep", "--excitation", "vel.h5", "-o", "vrig.h5", "--seed", "2")):
        r = run_cli_inprocess(*args, cwd=d)
        assert r.returncode == 0, r.stderr
    return read_sweep(d / "vrig.h5")


def _gp_auto(sweep, reduce_zeros: bool, monkeypatch):
    import warnings

    from dualdob.sysid import gaform, gpform, identify

    def choose(*a, **kw):
        return gaform.choose_structure(*a, **{**kw, "reduce_zeros": reduce_zeros})

    monkeypatch.setattr(gpform, "choose_structure", choose)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(sweep, platform=load_platform()).model.Gp


def test_auto_tries_one_zero_fewer_where_the_leading_zero_is_not_told_from_0(velocity_record, monkeypatch):
    """Ablation on the velocity record: rational:3/1 (b1) and rational:4/2 (b2) are passed over for a
    leading numerator coefficient whose interval holds 0. Without the step auto is left with the
    resonant form, which misses the lines (chi2/dof 571 measured); with it, rational:4/1 is within
    the noise (0.761 measured; 2 is beyond the 99.9 % point of chi2/dof on its 52 dof, 1.6)."""
    with_step = _gp_auto(velocity_record, True, monkeypatch)
    assert with_step.quality["form_choice"]["chosen"] == "rational:4/1", with_step.quality["form_choice"]["why"]
    assert with_step.quality["chi2_per_dof"] < 2.0
    without = _gp_auto(velocity_record, False, monkeypatch)
    assert without.quality["form_choice"]["chosen"] == "resonant"
    # 571 measured: a fit that misses the lines; 20 is 28x below it and 12x above the 99.9 % point (1.6)
    assert without.quality["chi2_per_dof"] > 20
