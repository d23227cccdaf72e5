"""Model structures (modes:N, rational:NP/NZ), the acceptance test, the auto choices, and the motor bench
with a flexible coupling (real data)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from dualdob.errors import DualdobWarning
from dualdob.lti import Rational
from dualdob.sweepfile import FRFData
from dualdob.synthetic import relative_noise
from dualdob.sysid.acceptance import assess, runs_test
from dualdob.sysid.errors import IdentificationError
from dualdob.sysid.gaform import fit_ga_form
from dualdob.sysid.gpform import fit_gp_form
from dualdob.sysid.structfit import crb_structure, fit_structure
from dualdob.sysid.structures import jacobian, parse_structure, rational_from_params, response
from dualdob.sysid.synthetic import velocity_object

from .conftest import run_cli_inprocess
from .realdata import motor_bench_frf, real_data_dir

EQ34 = Rational(np.array([3.439, 0.0, 0.0]), np.array([0.00035, 1.01, 29.63, 1720.0]))
CASES = {
    "modes:1": [50.0, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04],
    "modes:1+lag+delay": [50.0, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04, 3e-4, 2e-4],
    "modes:1+spring+lag": [0.002, 41.5, 0.35, 2 * np.pi * 60, 0.02, 2 * np.pi * 80, 0.03, 3.5e-4],
    "rational:3/2": [0.5, -0.2, 1.5, 2.0, 3.0, 2.5],
}


@pytest.mark.parametrize("spec", list(CASES))
@pytest.mark.parametrize("fs", [None, 5000.0])
def test_jacobian_matches_central_differences(spec, fs):
    st = parse_structure(spec)
    if st.kind == "rational":
        st = type(st)(**{**st.__dict__, "w_ref": 2 * np.pi * 17.0})
    p = np.array(CASES[spec], float)
    w = 2 * np.pi * np.geomspace(1, 300, 25)
    J = jacobian(st, p, w, fs)
    for i in range(p.size):
        h = 1e-6 * max(abs(p[i]), 1e-3)
        dp = np.zeros(p.size)
        dp[i] = h
        num = (response(st, p + dp, w, fs) - response(st, p - dp, w, fs)) / (2 * h)
        # central differences: error O(h^2 G''') ~ 1e-9 relative; 1e-5 of the column's size leaves 10^4 margin
        assert np.max(np.abs(J[:, i] - num)) <= 1e-5 * np.max(np.abs(num)) + 1e-12, (spec, i)


def test_zoh_response_matches_scipy_discretisation():
    st = parse_structure("modes:1+lag")
    p = np.array([3.4, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04, 3.5e-4])
    g = rational_from_params(st, p)
    f = np.geomspace(1, 1000, 30)
    bd, ad, _ = scipy.signal.cont2discrete((g.num, g.den), 1 / 5000.0, method="zoh")
    ref = scipy.signal.freqz(np.ravel(bd), ad, worN=f, fs=5000.0)[1]
    # both exact ZOH; the companion realisation of scipy loses ~1e-9 relative at this order
    assert np.allclose(response(st, p, 2 * np.pi * f, 5000.0), ref, rtol=1e-7, atol=0)


@pytest.mark.parametrize("spec", ["modes:1", "modes:1+lag+delay", "modes:1+spring+lag"])
def test_fit_recovers_the_truth_within_its_crb(spec):
    st = parse_structure(spec)
    p = np.array(CASES[spec], float)
    f = np.geomspace(1, 300, 80)
    G = response(st, p, 2 * np.pi * f)
    H, v = relative_noise(G, relative_sd=0.01 / np.sqrt(2), seed=3)
    m = fit_structure(FRFData(f, H, None, v), st)
    sd_crb = np.sqrt(np.diag(crb_structure(st, p, f, v)))
    est = np.array([q.value for q in m.params.values()])
    # a single seeded draw: |error| <= 4.5 sd has probability > 0.9999 per parameter under the CRB
    assert np.all(np.abs(est - p) <= 4.5 * sd_crb), (est - p) / sd_crb
    assert m.quality["acceptance"]["accepted"] if "acceptance" in m.quality else True


def test_rational_fit_reproduces_a_paper_plant():
    f = np.geomspace(1, 300, 80)
    G = EQ34.freqresp(2 * np.pi * f)
    H, v = relative_noise(G, relative_sd=0.01 / np.sqrt(2), seed=4)
    # the paper plant's b1 = b0 = 0: the fit says their intervals hold 0
    with pytest.warns(DualdobWarning, match="intervals of b0, b1 hold 0"):
        m = fit_ga_form(FRFData(f, H, None, v), form="rational:3/2")
    assert m.quality["spanning_zero"] == ["b0", "b1"]
    true = EQ34.den[1:] / EQ34.den[0]                       # monic a2, a1, a0
    a = np.array([m.params[k].value for k in ("a2", "a1", "a0")])
    sd = np.array([(m.params[k].ci95[1] - m.params[k].ci95[0]) / 3.92 for k in ("a2", "a1", "a0")])
    assert np.all(np.abs(a - true) <= 4.5 * sd)
    # chi2/dof of a right model is 1 +- sqrt(2 / dof): measured 0.99; 1.5 refuses a wrong structure
    assert m.quality["acceptance"]["accepted"] and m.quality["chi2_per_dof"] < 1.5


def test_runs_test_is_uniform_under_independence():
    rng = np.random.default_rng(7)
    p = np.array([runs_test(1 + 0.01 * (rng.standard_normal(60) + 1j * rng.standard_normal(60)), np.ones(60))["p_value"]
                  for _ in range(800)])
    # P(p < 0.05) for the Bonferroni pair is at most 0.05; the normal approximation of R is close at n = 60:
    # over 800 draws the fraction's sd is 0.0077, so [0.02, 0.08] is about 4 sd each way
    assert 0.02 <= np.mean(p < 0.05) <= 0.08


def test_wrong_fits_refused_whatever_the_variance():
    f = np.geomspace(1, 300, 60)
    w = 2 * np.pi * f
    G = EQ34.freqresp(w)
    # an angle (or displacement) read as acceleration: Ga / s^2
    H, v = relative_noise(G / (1j * w) ** 2, relative_sd=0.01 / np.sqrt(2), seed=5)
    try:
        with pytest.warns(DualdobWarning):
            m = fit_ga_form(FRFData(f, H, None, v), form="paper")
        assert not m.quality["acceptance"]["accepted"]
    except IdentificationError:
        pass                                                  # refused by the fit itself: also exit 2
    # data 20 dB off the model over half the band: refused whatever the variance (chi2/dof 0.5 here)
    H2 = G * np.where(f < 20, 10.0, 1.0)
    assert np.mean(np.abs(H2 - G) ** 2 / np.abs(10 * H2) ** 2) < 1 and not assess(H2, G).accepted


def test_cli_refusal_names_the_structure_that_fits(tmp_path):
    st = parse_structure("modes:1+lag")
    p = np.array([3.4, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04, 3.5e-4])
    f = np.geomspace(1, 300, 60)
    H, v = relative_noise(response(st, p, 2 * np.pi * f), relative_sd=0.005 / np.sqrt(2), seed=6)
    path = tmp_path / "frf.csv"
    np.savetxt(path, np.column_stack([f, H.real, H.imag, np.ones(f.size), v]), delimiter=",",
               header="freq_hz,re,im,coherence,variance")
    out = tmp_path / "model.json"
    # in this process: the message and the exit status are the subject (main turns the refusal into
    # both), not the interpreter's start-up
    r = run_cli_inprocess("identify", str(path), "--frf", "-o", str(out))
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("dualdob: error: ") and "--ga-form modes:1" in r.stderr
    r = run_cli_inprocess("identify", str(path), "--frf", "--ga-form", "auto", "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["Ga"]["quality"]["form_choice"]["chosen"].startswith("modes:1")
    r = run_cli_inprocess("identify", str(path), "--frf", "--ga-form", "modes:x", "-o", str(tmp_path / "m2.json"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "modes:N" in r.stderr


@pytest.mark.filterwarnings("ignore::dualdob.errors.DualdobWarning")     # the lag form's misfit, expected
def test_gp_auto_fits_an_unseen_higher_order_velocity_loop():
    # a velocity loop the forms have not seen: the paper plant with a slower, second-order Cv
    Ca = Rational(np.array([107 * 0.0003, 107.0]), np.polymul([0.67, 1.0], [0.00019, 1.0]))
    Cv = Rational(np.array([1000 * 0.2, 1000.0]), np.polymul([1.0, 1.0], [1 / 400.0, 1.0]))
    gv = velocity_object(EQ34, Ca, Cv)
    f = np.geomspace(1, 100, 25)
    H, v = relative_noise(gv.freqresp(2 * np.pi * f), relative_sd=1e-3 / np.sqrt(2), seed=8)
    m = fit_gp_form(FRFData(f, H, None, v), form="auto")
    assert m.quality["acceptance"]["accepted"], m.quality["form_choice"]
    lag = fit_gp_form(FRFData(f, H, None, v), form="lag2")
    assert m.quality["chi2_per_dof"] < lag.quality["chi2_per_dof"]
    d = fit_gp_form(FRFData(f, H, None, v), form="derived", derived=(EQ34, Ca, Cv))
    # the true structure: measured chi2/dof 0.63; 2 refuses a model error above the noise
    assert d.quality["chi2_per_dof"] < 2 and d.quality["acceptance"]["accepted"]


# ------------------------------------------------------------------------------ real data
def _motor_frf(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    path = real_data_dir() / "fditools_twomass" / f"Multisine{name}.mat"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    return motor_bench_frf(path)


@pytest.mark.filterwarnings("ignore::dualdob.errors.DualdobWarning")     # chi2/dof far above 1 on a real rig
@pytest.mark.parametrize("name", ["TypeA", "TypeB"])
def test_motor_bench_modes_at_the_nonparametric_peaks(name):
    f, H, v = _motor_frf(name)
    m = fit_ga_form(FRFData(f, H, None, v), form="modes:1")
    below = f < 70                                           # the anti-resonance lies below the resonance
    dip, peak = f[below][np.argmin(np.abs(H[below]))], f[np.argmax(np.abs(H))]
    grid = np.arange(f[0], f[-1] + 0.5, 1.0)                 # the records' 1 Hz line spacing
    G = np.abs(m.tf.freqresp(2 * np.pi * grid))
    g_below = grid < 70
    m_dip, m_peak = grid[g_below][np.argmin(G[g_below])], grid[np.argmax(G)]
    spacing = 1.0 if name == "TypeA" else float(np.min(np.diff(f)))
    assert abs(m_dip - dip) <= spacing and abs(m_peak - peak) <= spacing, (dip, m_dip, peak, m_peak)



#: Type B's modes:1+spring+lag fit (Ka, w0, z0, wz1, zz1, wp1, zp1, Ta), the transcript of
#: docs/identification.md: the other record's answer, a start independent of type A's lines.
TYPE_B_SPRING_LAG = [0.22678, 21.3504, 0.341522, 338.157, 0.0333565, 479.577, 0.0150753, 0.000110461]


@pytest.mark.filterwarnings("ignore::dualdob.errors.DualdobWarning")     # chi2/dof far above 1 on a real rig
def test_motor_bench_type_a_spring_below_the_band_from_the_default_starts(monkeypatch):
    """Type A's suspension lies below its 11 Hz lowest line: the default starts reach the minimum that
    type B's values reach, with the two-mass pair at the nonparametric estimate's dip and peak."""
    import dualdob.sysid.structfit as structfit

    f, H, v = _motor_frf("TypeA")
    st = parse_structure("modes:1+spring+lag")
    m = fit_structure(FRFData(f, H, None, v), st)
    assert m.params["w0"].value < 2 * np.pi * f[0]                        # the suspension below the band
    monkeypatch.setattr(structfit, "start_points", lambda *a: [np.array(TYPE_B_SPRING_LAG)])
    ref = fit_structure(FRFData(f, H, None, v), st)
    # the same minimum: measured equal to 1e-12 relative; 1e-6 is 1e6 times that
    assert m.quality["chi2"] == pytest.approx(ref.quality["chi2"], rel=1e-6)
    # median residual: measured 3.80 %; the spring-free fits stop at 7 % (modes:1+lag+delay) and 9.5 %
    # (modes:1), and a start that misplaces the suspension fails ("wz1 not identifiable")
    rel = np.abs(H - m.tf.freqresp(2 * np.pi * f)) / np.abs(H)
    assert np.median(rel) < 0.05
    below = f < 70                                           # the anti-resonance lies below the resonance
    dip, peak = f[below][np.argmin(np.abs(H[below]))], f[np.argmax(np.abs(H))]
    grid = np.arange(f[0], f[-1] + 0.5, 1.0)                 # the record's 1 Hz line spacing
    G = np.abs(m.tf.freqresp(2 * np.pi * grid))
    m_dip, m_peak = grid[grid < 70][np.argmin(G[grid < 70])], grid[np.argmax(G)]
    assert abs(m_dip - dip) <= 1.0 and abs(m_peak - peak) <= 1.0, (dip, m_dip, peak, m_peak)

def test_chain_on_a_two_mass_plant():
    """identify (modes:1+lag) -> tune -> verify -> export on a rigid-body plant with an anti-resonance
    and a resonance: the tuner and the export read only num/den, the robust set moves its resonance."""
    import dualdob.app.api as dd
    from dualdob.platform import load_platform
    from dualdob.sysid import identify
    from dualdob.sysid.synthetic import synthetic_sweep

    st = parse_structure("modes:1+lag")
    ga = rational_from_params(st, np.array([3.4, 2 * np.pi * 20, 0.05, 2 * np.pi * 35, 0.04, 3.5e-4]))
    P = load_platform().with_changes(Ga=ga, Ga_model=ga)
    sw = synthetic_sweep(ga, P.Ca, P.Cv, ga_freqs_hz=np.geomspace(1, 300, 30), gv_freqs_hz=np.geomspace(1, 100, 20),
                         method="steady", settle_s=0.0, min_window_s=0.1, seed=2)
    model = identify(sw, platform=P, ga_form="modes:1+lag", gp_form="lag2").model
    assert model.Ga.quality["acceptance"]["accepted"]
    # measured 1.4e-4 off, the CI's sd 1.9e-4 (1e-3 was 5 sd): widened to 2e-3, 10x that sd and
    # still far below the 40 % to the other mode
    assert abs(model.Ga.params["wp1"].value / (2 * np.pi * 35) - 1) < 2e-3
    # the default starts: one start ends at a local point on this plant (-1.7 dB band average against -20 dB)
    tuned = dd.tune(model, platform=P, options=dd.RunOptions(certificate="kkt"))
    assert tuned.run.result.stability["stable"]
    res = dd.verify(tuned.design, platform=P, freqs_hz=(10.0,), duration_s=4.0, noise=False)
    # at 10 Hz the observers reject base motion the three loops pass (about 4x on this plant)
    assert res.rows[0].rms["dual_dob"] < 0.5 * res.rows[0].rms["no_dob"]
    exp = dd.export(tuned.design, platform=P, formats=("f32",))
    assert "DUALDOB_CFA_GA_SOS" in exp.header_text


def test_derived_gp_is_the_velocity_loop_algebra_and_used_without_velocity_data():
    from dualdob.platform import load_platform
    from dualdob.sweepfile import SweepFile
    from dualdob.sysid import identify
    from dualdob.sysid.synthetic import stepped_sine

    P = load_platform()
    acc = stepped_sine(EQ34, "acceleration", np.geomspace(1, 300, 25), method="steady", settle_s=0.0,
                       min_window_s=0.1, noise_sd=0.01, seed=3)
    res = identify(SweepFile({"acceleration": acc}), platform=P, derive_gp=True)
    gp = res.model.Gp
    assert gp is not None and gp.quality["gp_form"] == "derived" and any("derived" in w for w in res.warnings)
    # the oracle: python-control's feedback of the same blocks, w/v = (Ga Ca Cv/s) / (1 + Ga Ca + Ga Ca Cv/s)
    import control

    ga, ca, cv = (control.tf(g.num, g.den) for g in (res.model.Ga.tf, P.Ca, P.Cv))
    s = control.tf("s")
    inner = control.feedback(ga * ca, 1)                      # a/r_a with the acceleration loop closed
    wv = control.feedback(inner * cv / s, 1)                  # w/v with the velocity loop closed
    w = 2 * np.pi * np.geomspace(0.5, 200, 30)
    ref = np.asarray(wv(1j * w)).ravel() / (1j * w)
    # the same closed loops by two algebras: measured 4.2e-16; 1e-8 is far above round-off
    assert np.allclose(gp.tf.freqresp(w), ref, rtol=1e-8)
    assert identify(SweepFile({"acceleration": acc}), platform=P).model.Gp is None


MAT_OPTS = ("--var", "input=iq_adx", "--var", "output=theta_mx", "--fs", "2500", "--excitation", "multisine",
            "--period", "2500", "--output-quantity", "angle")


def test_motor_bench_type_a_refusal_says_what_would_support_a_fit(tmp_path):
    """Type A from its MAT file: auto chooses among the stable structures only, and the refusal names the
    hold divided out of a measured (not held) input and the distortion this fully excited record cannot show."""
    path = real_data_dir() / "fditools_twomass" / "MultisineTypeA.mat"
    if not path.exists():
        pytest.skip(f"real data not found at {path}")
    out = tmp_path / "m.json"
    r = run_cli_inprocess("identify", str(path), *MAT_OPTS, "--ga-form", "auto", "-o", str(out))
    assert r.returncode == 2 and not out.exists() and r.stderr.count("\n") == 1
    # the structure refused (the one auto chose) is no unstable rational
    assert "unstable" not in r.stderr and "right half-plane" not in r.stderr, r.stderr
    assert "fit them undivided: --sampling none" in r.stderr and "--sampling zoh" not in r.stderr
    assert "dualdob excite odd-odd" in r.stderr
