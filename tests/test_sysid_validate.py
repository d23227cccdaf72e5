"""Gp forms (lag2, resonant, auto), validation on a second data set (compare / resid), merged
experiments, implausible fits refused (and --force), degenerate data and wrong files refused
before reading."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from dualdob.platform import load_platform
from dualdob.sweepfile import FRFData, SweepFile, read_sweep, write_sweep
from dualdob.sysid.forms import gp_response
from dualdob.sysid.frf import estimate_frf
from dualdob.sysid.gpform import fit_gp_form, fit_gp_resonant
from dualdob.sysid.synthetic import broadband, synthetic_sweep
from dualdob.sysid.validate import cross_independence, fit_percent, whiteness

from .test_sysid_cli import run


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory) -> dict[str, Path]:
    P = load_platform()
    d = tmp_path_factory.mktemp("val")
    out = {}
    for seed, nsd in ((11, 0.05), (12, 0.2)):
        sw = synthetic_sweep(P.Ga, P.Ca, P.Cv, seed=seed, ga_freqs_hz=np.geomspace(0.5, 200, 30),
                             gv_freqs_hz=np.geomspace(1, 100, 15), settle_s=0.8, accel_noise_sd=nsd)
        write_sweep(d / f"s{seed}.h5", sw)
        write_sweep(d / f"vel{seed}.h5", SweepFile({"velocity": sw.experiments["velocity"]}, source="v"))
        write_sweep(d / f"acc{seed}.h5", SweepFile({"acceleration": sw.experiments["acceleration"]}, source="a",
                                                   truth=sw.truth))
        out[seed] = d / f"s{seed}.h5"
    out["dir"] = d
    return out


def test_resonant_form_recovers_a_complex_pair_and_matches_lag2_on_real_poles():
    f = np.geomspace(1, 300, 40)
    w = 2 * np.pi * f
    wv, xv = 2 * np.pi * 60, 0.45
    H = gp_response(1.2, 2 * xv / wv, 1 / wv**2, w, 3e-4)
    m = fit_gp_resonant(FRFData(f, H, None, np.full(f.size, 1e-24)), fit_gain=True, fit_delay=True, from_velocity=False)
    # noise-free lines: measured exact (the delay 3.3e-16 off); 1e-6 and 1e-5 are far above the
    # solver's 1e-14 stopping tolerance
    assert m.params["wv"].value == pytest.approx(wv, rel=1e-6) and m.params["xv"].value == pytest.approx(xv, rel=1e-6)
    assert m.params["K"].value == pytest.approx(1.2, rel=1e-6) and m.delay_s == pytest.approx(3e-4, rel=1e-5)
    # the covariance in (wv, xv) is the delta-method image of (a1, a2): check it by Monte Carlo
    rng = np.random.default_rng(5)
    H0 = gp_response(1.0, 2 * xv / wv, 1 / wv**2, w)
    var = (0.01 * np.abs(H0)) ** 2
    est = []
    for _ in range(60):
        n = np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
        mm = fit_gp_resonant(FRFData(f, H0 + n, None, var), from_velocity=False)
        est.append([mm.params["wv"].value, mm.params["xv"].value])
    sd_mc = np.std(est, axis=0, ddof=1)
    sd_cov = np.sqrt(np.diag(mm.covariance))
    # a sample sd of 60 draws scatters by 1/sqrt(2 * 59) = 9 %: 30 % is 3.3 sd (measured at most
    # 9 % here, 18 % over seeds 5-8)
    assert np.all(np.abs(sd_mc / sd_cov - 1) < 0.3), (sd_mc, sd_cov)
    # real poles: the resonant form is lag2's family with xv >= 1; same response
    T1, T2 = 0.006, 0.0008
    Hr = gp_response(1.0, T1 + T2, T1 * T2, w)
    fr = FRFData(f, Hr, None, np.full(f.size, 1e-26))
    r = fit_gp_form(fr, form="resonant", from_velocity=False)
    lag = fit_gp_form(fr, form="lag2", from_velocity=False)
    assert r.params["xv"].value > 1
    # noise-free lines, both fits at the same minimum: measured equal; 1e-6 allows the solvers'
    # 1e-14 stopping through the two parametrisations
    assert np.allclose(r.tf.den, lag.tf.den, rtol=1e-6)


def test_reference_velocity_object_resonant_reaches_chi2_2_and_auto_says_why(sweeps):
    E = estimate_frf(read_sweep(sweeps[11]).experiments["velocity"])
    lag = fit_gp_form(E, form="lag2", fit_gain=True, fit_delay=True, band_hz=(2, 100))
    res = fit_gp_form(E, form="resonant", fit_gain=True, fit_delay=True, band_hz=(2, 100))
    assert lag.quality["chi2_per_dof"] > 5 and res.quality["chi2_per_dof"] <= 2
    auto = fit_gp_form(E, form="auto", fit_gain=True, fit_delay=True, band_hz=(2, 100))
    ch = auto.quality["form_choice"]
    rows = {r["structure"]: r for r in ch["tried"]}
    assert auto.quality["gp_form"] == ch["chosen"] and auto.quality["chi2_per_dof"] <= 2
    assert rows[ch["chosen"]]["bic"] < rows["lag2"]["bic"] and "BIC" in ch["criterion"] and ch["why"]
    # the true velocity loop's dominant complex pair (6th-order object), from the platform
    P = load_platform()
    from dualdob.velocity import velocity_object

    poles = velocity_object(P.Ga, P.Ca, P.Cv).poles()
    pair = poles[np.argmax(np.abs(poles.imag) > 0)]
    # a second-order form of the sixth-order object: measured 1.4 % and 0.6 % low here (1.2-3.0 %
    # and 0.6-1.9 % over seeds 11-14, the reduction's bias of about 1.2 % plus noise of sd 0.8 %
    # and 0.6 % from the CIs); 0.05 was 2 sd past the worst seed, widened to 0.1, the bias plus
    # 10 sd
    assert abs(res.params["wv"].value / abs(pair) - 1) < 0.1
    assert abs(res.params["xv"].value / (-pair.real / abs(pair)) - 1) < 0.1


def test_auto_keeps_lag2_when_the_poles_are_real():
    f = np.geomspace(1, 300, 40)
    w = 2 * np.pi * f
    rng = np.random.default_rng(2)
    H0 = gp_response(1.0, 0.0068, 0.006 * 0.0008, w)
    var = (0.01 * np.abs(H0)) ** 2
    H = H0 + np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    m = fit_gp_form(FRFData(f, H, None, var), form="auto", from_velocity=False)
    # same number of parameters, real poles: the same optimum; AIC ties go to lag2 (the paper's form)
    assert m.quality["form_choice"]["chosen"] == "lag2" and "T1" in m.params


def test_resid_statistics_against_scipy_and_a_white_sequence():
    rng = np.random.default_rng(0)
    e = rng.standard_normal(4000)
    u = rng.standard_normal(4000)
    w = whiteness(e, 20)
    assert w["passed"] and w["dof"] == 20
    # the autocorrelation equals scipy.signal.correlate normalised by r(0)
    c = scipy.signal.correlate(e - e.mean(), e - e.mean(), mode="full")
    r = c[e.size: e.size + 20] / c[e.size - 1]
    # the same sums in another order: measured 1.6e-17 (2.5e-15 relative); atol 1e-12 and the default
    # rtol are far above round-off
    assert np.allclose(w["r"], np.abs(r), atol=1e-12)
    assert cross_independence(u, e, 20)["passed"]
    # coloured residual and residual correlated with the input fail
    col = scipy.signal.lfilter([1.0], [1.0, -0.5], e)
    assert not whiteness(col, 20)["passed"]
    assert not cross_independence(u, e + 0.2 * np.roll(u, 3), 20)["passed"]
    # the closed form of the NRMSE fit: measured equal; approx's default 1e-6 allows the sums' order
    assert fit_percent(np.arange(5.0), np.arange(5.0) + 0.1) == pytest.approx(100 * (1 - np.sqrt(5 * 0.01) / np.sqrt(10)))


def test_validate_writes_compare_and_resid_figures_into_model_json(sweeps, tmp_path):
    out = tmp_path / "m.json"
    p = run(str(sweeps[11]), "--validate", str(sweeps[12]), "--gp-form", "lag2", "-o", str(out))
    assert p.returncode == 0, p.stderr
    v = json.loads(out.read_text())["diagnostics"]["validation"]
    ga, gp = v["Ga"], v["Gp"]
    # thresholds of a right model on an independent sweep: measured 99.65 % and 98.96 %
    assert ga["fit_percent"] > 99 and gp["fit_percent"] > 95
    # right model, right variances: the normalised residual is about 1 in every band
    assert all(0.5 < b["rms_normalised_residual"] < 1.6 for b in ga["bands"])
    assert ga["time"]["whiteness"]["passed"] and ga["time"]["independence"]["passed"]
    # the 3-parameter Gp form leaves model error (the true loop is of 6th order): resid says so
    assert not gp["time"]["whiteness"]["passed"]
    assert "validation Ga on" in p.stdout and "whiteness" in p.stdout


def test_validation_file_of_another_experiment_is_refused(sweeps, tmp_path):
    d = sweeps["dir"]
    out = tmp_path / "m.json"
    p = run(str(d / "acc11.h5"), "--validate", str(d / "vel12.h5"), "-o", str(out))
    assert p.returncode == 2 and not out.exists()
    assert p.stderr.count("\n") == 1 and "the validation data hold velocity, but the model was fitted on acceleration" in p.stderr


def test_merge_pools_experiments_with_their_own_variances(sweeps, tmp_path):
    out = tmp_path / "m.json"
    p = run("--merge", str(sweeps[11]), str(sweeps[12]), "--gp-form", "resonant", "-o", str(out))
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    parts = doc["diagnostics"]["merge"]["Ga"]
    assert [q["n_lines"] for q in parts] == [30, 30] and all("from the data" in q["variance"] for q in parts)
    assert all(0.5 < q["chi2_per_line"] < 2 for q in parts)
    assert len(doc["Ga"]["lines_used"]) == 60
    # the merged interval is no wider than the better experiment's alone
    one = tmp_path / "one.json"
    assert run(str(sweeps[11]), "-o", str(one)).returncode == 0
    alone = json.loads(one.read_text())["Ga"]["params"]
    for k in ("Ka", "wn", "xi", "Ta"):
        w_m = np.diff(doc["Ga"]["params"][k]["ci95"])[0]
        w_1 = np.diff(alone[k]["ci95"])[0]
        assert w_m <= w_1 * 1.01, k
    # an FRF without variance gets its own, from its own fit's residual
    E = estimate_frf(read_sweep(sweeps[12]).experiments["acceleration"])
    tab = tmp_path / "frf.csv"
    np.savetxt(tab, np.column_stack([E.freq_hz, E.H.real, E.H.imag]), delimiter=",")
    # (the table is the sampled response: fit both through the hold at the sweep's rate)
    p = run("--merge", str(sweeps[11]), str(tab), "--frf", "--sampling", "zoh", "--fs", "5kHz", "-o", str(out))
    assert p.returncode == 0, p.stderr
    parts = json.loads(out.read_text())["diagnostics"]["merge"]["Ga"]
    assert "estimated from its own fit" in parts[1]["variance"]
    p = run(str(sweeps[11]), str(sweeps[12]), "-o", str(out))
    assert p.returncode == 2 and "pass --merge" in p.stderr


@pytest.fixture(scope="module")
def accel_csv(tmp_path_factory) -> Path:
    P = load_platform()
    e = broadband(P.Ga, "acceleration", kind="chirp", fs_hz=5000, duration_s=8, noise_sd=0.01, seed=1)
    p = tmp_path_factory.mktemp("acc") / "accel.csv"
    np.savetxt(p, np.column_stack([e.input, e.output]), delimiter=",", fmt="%.10g")
    return p


def test_implausible_fit_refused_with_cause_and_force_writes_it(accel_csv, tmp_path):
    out = tmp_path / "m.json"
    # in the lag form (a rational of high enough order can follow anything; the slope test of the
    # declared quantity is what tells acceleration from velocity data)
    p = run(str(accel_csv), "--fs", "5000", "--experiment", "velocity", "--gp-form", "lag2", "-o", str(out))
    assert p.returncode == 2 and not out.exists()
    # the slope test sees the acceleration object's +40 dB/decade where a velocity loop is flat
    assert p.stderr.count("\n") == 1 and "behaves like an acceleration" in p.stderr and "--experiment" in p.stderr \
        and "--force" in p.stderr
    p = run(str(accel_csv), "--fs", "5000", "--experiment", "velocity", "--gp-form", "lag2", "--force", "-o", str(out))
    assert p.returncode == 0 and out.exists()
    doc = json.loads(out.read_text())
    assert doc["diagnostics"]["forced"] and "written because of --force" in p.stdout
    # the right experiment, fitted through the hold of the sampled record, passes
    assert run(str(accel_csv), "--fs", "5000", "--sampling", "zoh", "-o", str(out)).returncode == 0


def test_degenerate_data_refused_up_front_without_numpy_warnings(accel_csv, tmp_path):
    d = np.loadtxt(accel_csv, delimiter=",")
    f = np.geomspace(1, 100, 30)
    cases = {
        "zero_in.csv": (np.column_stack([0 * d[:, 0], d[:, 1]]), ("--fs", "5000"), "the input is constant"),
        "zero_out.csv": (np.column_stack([d[:, 0], 0 * d[:, 1]]), ("--fs", "5000"), "the output is constant"),
        "zero_frf.csv": (np.column_stack([f, 0 * f, 0 * f]), ("--frf",), "the FRF is zero at every line"),
        "few.csv": (np.column_stack([f[:4], f[:4], f[:4]]), ("--frf",), "paper needs >= 8 lines in the band; there are 4 usable lines"),
    }
    for name, (data, opts, msg) in cases.items():
        p = tmp_path / name
        np.savetxt(p, data, delimiter=",")
        out = tmp_path / "m.json"
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            r = run(str(p), *opts, "-o", str(out))
        assert r.returncode == 2 and not out.exists(), (name, r.stderr)
        assert r.stderr.count("\n") == 1 and msg in r.stderr and "Warning" not in r.stderr, (name, r.stderr)


def test_wrong_files_are_named_with_the_command_that_takes_them(sweeps, tmp_path):
    import h5py

    model = tmp_path / "model.json"
    assert run(str(sweeps[11]), "-o", str(model)).returncode == 0
    design = tmp_path / "design.json"
    design.write_text('{"schema": "dualdob.design", "version": 1}')
    png = tmp_path / "fit.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    empty = tmp_path / "empty.csv"
    empty.write_text("# nothing\n")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["schema"] = "acme.rig"
    for path, msg in ((model, "is a dualdob model (model.json), not an input of identify; `dualdob tune --model`"),
                      (design, "is a dualdob design"), (png, "is an image"), (empty, "is empty"),
                      (other, "is an HDF5 file of another schema (schema 'acme.rig')")):
        out = tmp_path / "new.json"
        r = run(str(path), "-o", str(out))
        assert r.returncode == 2 and not out.exists() and r.stderr.count("\n") == 1 and msg in r.stderr, r.stderr
        assert "sampling rate" not in r.stderr


def test_tune_takes_a_resonant_gp_and_gives_a_stable_design(sweeps, tmp_path):
    from dualdob.cli.main import main

    model = tmp_path / "model.json"
    assert run(str(sweeps[11]), "--gp-form", "resonant", "-o", str(model)).returncode == 0
    doc = json.loads(model.read_text())
    assert set(doc["Gp"]["params"]) == {"wv", "xv"}
    design = tmp_path / "design.json"
    import contextlib
    import io

    code = 0
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main(["tune", "--band", "1-20Hz", "--model", str(model), "-o", str(design)])
        except SystemExit as exc:
            code = int(exc.code or 0)
    assert code == 0
    dj = json.loads(design.read_text())
    assert dj["models"]["source"] == str(model)
    # the tuner designed on the resonant Gp~ (its denominator), and the loop is stable; the
    # coefficients through the JSON files (a float's repr round-trips): measured equal
    assert np.allclose(dj["models"]["Gp"]["den"], doc["Gp"]["den"])
    st = dj["stability"]
    assert st.get("stable", st.get("multirate", {}).get("stable")) is True, st


def test_plausibility_rules():
    from dualdob.lti import Rational
    from dualdob.modelfile import FittedModel, Param
    from dualdob.sysid.plausibility import implausibility

    tf = Rational(np.ones(1), np.array([1.0, 0.0]))

    def m(params, chi=1.0):
        return FittedModel("f", params, tf, quality={"chi2_per_dof": chi})

    assert implausibility("Gp", m({"T1": Param(2e-3, "s", (1e-3, 3e-3))}), "velocity") == []
    r = implausibility("Gp", m({"T1": Param(1e-3, "s", (-1e-3, 3e-3))}), "velocity")
    assert len(r) == 1 and "T1" in r[0] and "time constant must be positive" in r[0]
    r = implausibility("Gp", m({"xv": Param(0.1, "1", (-0.05, 0.25))}), "velocity")
    assert len(r) == 1 and "damping" in r[0]
    # chi2/dof is no criterion (the acceptance test judges the residual)
    assert implausibility("Ga", m({"wn": Param(40.0, "rad/s", (39.0, 41.0))}, chi=150.0), "acceleration") == []
    # a parameter the fit already fixed or bounded one-sidedly (with a note saying why) is not counted again
    assert implausibility("Ga", m({"xi": Param(1e-3, "1", (0.0, 5e-3), "not resolved")}), "acceleration") == []


def test_auto_without_variances_uses_the_estimated_noise_aic():
    f = np.geomspace(1, 300, 40)
    w = 2 * np.pi * f
    wv, xv = 2 * np.pi * 50, 0.5
    rng = np.random.default_rng(4)
    H = gp_response(1.0, 2 * xv / wv, 1 / wv**2, w) * (1 + 0.01 * (rng.standard_normal(f.size)
                                                                    + 1j * rng.standard_normal(f.size)))
    m = fit_gp_form(FRFData(f, H, None, None), form="auto", from_velocity=False)
    ch = m.quality["form_choice"]
    assert ch["chosen"] == "resonant" and "relative weights" in ch["criterion"]
    assert m.params["xv"].ci95[0] < xv < m.params["xv"].ci95[1]
