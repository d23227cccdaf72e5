"""Estimation for any rig: output quantities and units, the slope test, ``--sampling auto``, MIMO
``H = Y U^-1``, closed-loop records (``S_yr / S_ur``), ``--var NAME:COL`` and FRF tables by header."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.io
import scipy.signal

from dualdob.cli.optionnames import option_namer
from dualdob.discretize import discretize_zoh, zoh_frequency_response
from dualdob.lti import Rational
from dualdob.platform import load_platform
from dualdob.sweepfile import Experiment, SweepFile, read_sweep, write_sweep
from dualdob.sysid import identify
from dualdob.sysid.closedloop import indirect_frf
from dualdob.sysid.errors import IdentificationError
from dualdob.sysid.forms import ga_from_rational, ga_rational
from dualdob.sysid.frf import estimate_frf
from dualdob.sysid.loopsim import closed_loop_record, h1_closed_loop_bias
from dualdob.sysid.mimo import MimoRecord, mimo_channel, mimo_frf
from dualdob.sysid.quantity import accel_slopes, alias_bound, check_quantity, hold_kernel, output_quantity, to_object
from dualdob.sysid.readers import read_frf_text
from dualdob.sysid.synthetic import broadband, discrete_truth, zoh_filter

from .test_sysid_cli import run

FS = 5000.0


@pytest.fixture(scope="module")
def plant():
    P = load_platform()
    Ga = P.Ga
    theta = Rational(np.array([Ga.num[0]]), Ga.den)        # Ga / s^2 (Ga's numerator is Ka' s^2)
    assert np.all(Ga.num[1:] == 0)
    return P, Ga, theta


def _bad(p, out):
    """A refusal: exit 2, one line on stderr, no model.json."""
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and lines[0].startswith("dualdob: error:"), p.stderr
    assert not out.exists() and "Traceback" not in p.stderr
    return lines[0]


# ------------------------------------------------------------------------------------------ quantities
def test_alias_sum_of_the_hold_is_the_state_space_zoh(plant):
    """The derivation behind the conversion: G_d = Z(w) sum_k G(j w_k) w/w_k, checked against the
    state-space ZOH (an independent computation) on the angle object, whose aliases fall as 1/w^3."""
    _, _, theta = plant
    f = np.geomspace(1, 0.45 * FS, 25)
    w = 2 * np.pi * f
    ws = 2 * np.pi * FS
    K = 1500
    s = sum(theta(1j * (w + k * ws)) * w / (w + k * ws) for k in range(-K, K + 1))
    Gd = zoh_frequency_response(theta, w, FS)
    # the truncated tail: |theta(j w_k)| w/w_k <= |theta(j w_K)| (K/k)^3 w/w_K, summed over |k| > K
    tail = 2 * np.abs(theta(1j * (K * ws))) * (w / (K * ws)) * K / 2
    assert np.all(np.abs(hold_kernel(w, FS) * s - Gd) <= tail + 1e-12 * np.abs(Gd))


def test_angle_lines_through_the_hold_give_the_continuous_object_within_the_alias_bound(plant):
    _, Ga, theta = plant
    f = np.geomspace(0.5, 0.45 * FS, 60)
    w = 2 * np.pi * f
    H = zoh_frequency_response(theta, w, FS)                  # what a sampled angle record measures
    E = replace(_est(f, H), variance=np.full(f.size, 1e-6))
    A = to_object(E, output_quantity("angle"), "acceleration", hold_fs_hz=FS)
    err = np.abs(A.H - Ga(1j * w))
    bound = alias_bound(Ga, f, FS, 2)
    assert np.all(err <= bound * (1 + 1e-6) + 1e-12 * np.abs(Ga(1j * w)))
    # the bound is small where a fit reaches: below a tenth of fs the aliases are < 1e-3 of Ga
    low = f < FS / 10
    assert np.all(bound[low] < 1e-3 * np.abs(Ga(1j * w[low])))
    # without dividing out the hold, the half-sample delay stays: an error of w T/2 (here > 100x the bound)
    naive = to_object(E, output_quantity("angle"), "acceleration")
    k = np.argmin(np.abs(f - FS / 20))
    assert abs(naive.H[k] - Ga(1j * w[k])) > 100 * bound[k]
    # the variance's scaling is a closed form: measured equal (allclose's defaults)
    assert np.allclose(A.variance, 1e-6 * np.abs(w ** 2 / hold_kernel(w, FS)) ** 2)


def _est(f, H, var=None):
    from dualdob.sysid.frf import FRFEstimate

    return FRFEstimate("acceleration", "h1", np.asarray(f, float), np.asarray(H, complex), var, None)


def test_units_and_sensitivities():
    assert output_quantity(None, "deg").quantity == "angle"
    assert output_quantity(None, "g").scale == 9.80665
    # unit scales are a product or two of constants: measured equal; approx's default 1e-6 allows
    # their rounding
    assert output_quantity("velocity", "deg/s").scale == pytest.approx(np.pi / 180)
    # 1 mV from a 100 mV/g accelerometer is 0.01 g
    assert output_quantity(None, "mV", "100mV/g").scale == pytest.approx(0.01 * 9.80665)
    q = output_quantity(None, "V", "20mV/deg/s")
    assert q.quantity == "velocity" and q.scale == pytest.approx(np.pi / 180 / 0.02)
    for args, needle in (((None, "mV"), "sensitivity"), (("angle", "deg/s"), "a unit of velocity"),
                         ((None, "furlong"), "unknown"), ((None, "deg", "1mV/g"), "drop it")):
        with pytest.raises(IdentificationError, match=needle):
            output_quantity(*args)


def test_slope_test_names_the_likely_quantity():
    f = np.geomspace(0.5, 200, 40)
    s = 2j * np.pi * f
    spring_angle = 1 / (s**2 / 40**2 + 0.7 * s / 40 + 1)           # flat, resonance at 6.4 Hz
    rigid_angle = 1 / s**2

    def paper(below):
        return accel_slopes("paper", below_resonance=below)

    def generic(below):
        return accel_slopes("modes:1", below_resonance=below)

    for H, slopes, likely in ((spring_angle, paper, "angle"), (rigid_angle, generic, "angle"),
                              (spring_angle * s, paper, "velocity")):
        with pytest.raises(IdentificationError, match=f"behaves like an? {likely}"):
            check_quantity(f, H, "acceleration", slopes, target="acceleration")
    assert check_quantity(f, spring_angle * s**2, "acceleration", paper, target="acceleration").ok
    assert check_quantity(f, spring_angle, "angle", paper, target="acceleration").ok
    # a band above the resonance does not bend: the plateau of an acceleration is not an angle
    hi = f > 30
    assert check_quantity(f[hi], (spring_angle * s**2)[hi], "acceleration", paper, target="acceleration").ok


@pytest.fixture(scope="module")
def angle_csv(plant, tmp_path_factory):
    """An encoder's angle in degrees: a sweep file (quick to read) and a short CSV (bad options)."""
    _, _, theta = plant
    e = broadband(theta, "acceleration", kind="noise", duration_s=8, noise_sd=2e-5, seed=1, f_lo_hz=0.5, f_hi_hz=400)
    d = tmp_path_factory.mktemp("ang")
    write_sweep(d / "angle.h5", SweepFile({"acceleration": replace(e, output=np.degrees(e.output), output_units="deg")}))
    np.savetxt(d / "angle.csv", np.column_stack([e.input, np.degrees(e.output)])[:4000], delimiter=",",
               header="u,theta_deg", comments="", fmt="%.12g")
    return d / "angle.h5"


def test_angle_record_declared_in_degrees_is_identified_and_undeclared_is_refused(angle_csv, plant, tmp_path):
    import json

    truth = dict(zip(("Ka", "wn", "xi", "Ta"), ga_from_rational(plant[1])))
    out = tmp_path / "m.json"
    got = {}
    for smp in ("zoh", "none"):
        p = run(str(angle_csv), "--output-unit", "deg", "--sampling", smp, "--json", "-o", str(out))
        assert p.returncode == 0, p.stderr
        got[smp] = {k: v["value"] for k, v in json.loads(p.stdout)["Ga"]["params"].items()}
        ci = json.loads(p.stdout)["Ga"]["params"]
        for k in ("Ka", "wn", "xi"):
            # the 95 % interval, widened 2x: a single seed's interval misses the truth 5 % of the time
            lo, hi = ci[k]["ci95"]
            c, h = (lo + hi) / 2, (hi - lo)
            assert abs(truth[k] - c) <= h, (smp, k, truth[k], lo, hi)
    # a continuous fit of lines that carry the hold absorbs its half-sample delay into Ta: T/2 = 0.1 ms
    # (measured 0.997e-4 to 1.023e-4 s on five seeds, a spread of 1 %; first order in w T/2 < 0.06 over the band)
    assert got["none"]["Ta"] - got["zoh"]["Ta"] == pytest.approx(0.5 / 5000, rel=0.1)
    assert abs(got["zoh"]["Ta"] - truth["Ta"]) < abs(got["none"]["Ta"] - truth["Ta"])
    doc = json.loads(out.read_text())
    assert doc["diagnostics"]["output_quantity"]["acceleration"]["unit"] == "deg"
    # read as acceleration (the default), the flat angle is refused, naming the quantity
    out2 = tmp_path / "never.json"
    line = _bad(run(str(angle_csv), "-o", str(out2)), out2)
    assert "behaves like an angle" in line and "--output-quantity angle" in line


def test_bad_quantity_options_one_line(angle_csv, tmp_path):
    angle_csv = angle_csv.with_suffix(".csv")
    out = tmp_path / "never.json"
    for args, needle in ((("--output-unit", "mV"), "--output-sensitivity"),
                         (("--output-quantity", "angle", "--output-unit", "g"), "a unit of acceleration"),
                         (("--output-unit", "deg", "--merge", str(angle_csv)), "not supported")):
        line = _bad(run(str(angle_csv), "--fs", "5000", *args, "-o", str(out)), out)
        assert needle in line, line


# ------------------------------------------------------------------------------------------ sampling auto
def test_sampling_auto_fits_a_933hz_mode_through_the_hold_and_says_so():
    wn = 2 * np.pi * 933
    g = ga_rational([2.0, wn, 0.03, 1 / (2 * np.pi * 3000)])
    e = broadband(g, "acceleration", kind="noise", fs_hz=4000, duration_s=8, noise_sd=0.02, seed=0, f_lo_hz=50,
                  f_hi_hz=1900)
    sw = SweepFile({"acceleration": e})
    r = identify(sw, sampling="auto", hold_known=False, band_ga_hz=(100, 1500))
    s = r.model.diagnostics["sampling"]
    assert s["zoh"] and "above a tenth of the Nyquist rate" in s["why"]
    # 932.99-933.01 Hz on three seeds; 0.5 Hz is 30x that spread
    assert abs(r.model.Ga.params["wn"].value / (2 * np.pi) - 933) < 0.5
    # the continuous fit of the same lines is refused, pointing at the hold
    with pytest.raises(IdentificationError, match="through the hold: sampling zoh") as ei:
        identify(sw, sampling="none", hold_known=False, band_ga_hz=(100, 1500))
    assert "through the hold: --sampling zoh" in ei.value.render(option_namer(("identify",)))


# ------------------------------------------------------------------------------------------ MAT columns, FRF headers
def test_mat_matrix_columns(plant, tmp_path):
    import json

    e = broadband(plant[1], "acceleration", kind="noise", duration_s=8, noise_sd=0.05, seed=4)
    D = np.column_stack([np.zeros_like(e.input), e.input, e.output])
    p = tmp_path / "rig.mat"
    scipy.io.savemat(p, {"D": D, "u": e.input[:, None], "y": e.output[:, None], "fs": FS})
    out = tmp_path / "m.json"
    a = run(str(p), "--var", "input=D:1", "--var", "output=D:2", "--json", "-o", str(out))
    b = run(str(p), "--json", "-o", str(out))
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    assert json.loads(a.stdout)["Ga"]["params"] == json.loads(b.stdout)["Ga"]["params"]
    never = tmp_path / "never.json"
    line = _bad(run(str(p), "--var", "input=D:1", "--var", "output=D:3", "-o", str(never)), never)
    assert "column out of range" in line and "columns 0-2" in line
    line = _bad(run(str(p), "--var", "input=D:x", "-o", str(never)), never)
    assert "column number" in line


def test_frf_table_read_by_header_names(tmp_path):
    f = np.geomspace(1, 100, 12)
    H = 1 / (1 + 1j * f / 10)
    coh = np.linspace(0.9, 0.99, 12)
    a, b = tmp_path / "pos.csv", tmp_path / "named.csv"
    np.savetxt(a, np.column_stack([f, H.real, H.imag, coh]), delimiter=",")
    np.savetxt(b, np.column_stack([H.imag, coh, f, H.real]), delimiter=",", header="Imag,coh,Freq [Hz],Real",
               comments="")
    A, B = read_frf_text(a), read_frf_text(b)
    assert np.array_equal(A.freq_hz, B.freq_hz) and np.array_equal(A.H, B.H) and np.array_equal(A.coherence, B.coherence)
    c = tmp_path / "var.csv"
    np.savetxt(c, np.column_stack([f, H.real, H.imag, coh * 1e-4]), delimiter=",", header="f,re,im,var", comments="")
    C = read_frf_text(c)
    # savetxt's 18 digits round-trip a float64 exactly (measured equal)
    assert C.coherence is None and np.allclose(C.variance, coh * 1e-4)
    bad = tmp_path / "bad.csv"
    np.savetxt(bad, np.column_stack([f, H.real, H.imag]), delimiter=",", header="f,re,phase", comments="")
    from dualdob.errors import SweepFileError

    with pytest.raises(SweepFileError, match="'phase' is not an FRF column"):
        read_frf_text(bad)


# ------------------------------------------------------------------------------------------ MIMO
def _mimo_system(plant):
    _, Ga, _ = plant
    G = [[Ga, Rational(0.3 * Ga.num, Ga.den)],
         [Rational(np.array([0.2, 0.0]), np.array([0.01, 1.0])), Rational(2 * Ga.num, Ga.den)]]
    return G


def _mimo_records(G, inputs, noise_sd, seed):
    rng = np.random.default_rng(seed)
    recs = []
    for i, u in enumerate(inputs):
        y = np.column_stack([sum(zoh_filter(G[r][c], FS, u[:, c]) for c in range(2)) for r in range(2)])
        recs.append(MimoRecord(FS, u, y + noise_sd * rng.standard_normal(y.shape), f"exp{i}"))
    return recs


def test_mimo_y_u_inverse_against_the_discrete_truth(plant):
    G = _mimo_system(plant)
    N, P = 1000, 8                                    # period of 1000 samples (5 Hz lines), 8 periods
    rng = np.random.default_rng(2)
    k = np.arange(1, 100)
    X = np.zeros(N // 2 + 1, complex)
    X[k] = np.exp(2j * np.pi * rng.random(k.size))
    m1 = np.tile(np.fft.irfft(X, N), P)
    X[k] = np.exp(2j * np.pi * rng.random(k.size))
    m2 = np.tile(np.fft.irfft(X, N), P)
    # orthogonal design: [m1, m2] then [m1, -m2] (a 2x2 Hadamard pattern of the same multisines)
    recs = _mimo_records(G, [np.column_stack([m1, m2]), np.column_stack([m1, -m2])], 0.0, 0)
    # drop three periods (the transient) by starting the records three periods in
    recs = [replace(r, inputs=r.inputs[3 * N:], outputs=r.outputs[3 * N:]) for r in recs]
    M = mimo_frf(recs, period_samples=N)
    # bins times df, measured equal; the condition of an orthogonal design is 1 (measured
    # 1 + 7e-16), and 1.5 refuses a nearly singular pair of experiments
    assert M.freq_hz.size == k.size and np.allclose(M.freq_hz, k * FS / N)
    assert M.cond.max() < 1.5                   # Hadamard with two similar-power multisines
    for r in range(2):
        for c in range(2):
            T = discrete_truth(G[r][c], FS, M.freq_hz)
            # noise-free periodic steady state: exact up to the transient left after three periods
            # (the slowest pole, 14.5 rad/s, decays by e^-2.9 per 0.2 s period: 2e-4 of it at the start
            # of the fourth, 4e-5 averaged over the five kept, well inside 1e-3 of the largest line)
            assert np.max(np.abs(M.H[:, r, c] - T) / np.abs(T).max()) < 1e-3, (r, c)
    # per line, Y U^-1 of the two experiments' period-averaged spectra (numpy.linalg.solve) agrees
    Us = [np.fft.rfft(x.inputs.reshape(-1, N, 2).mean(0), axis=0)[k] for x in recs]
    Ys = [np.fft.rfft(x.outputs.reshape(-1, N, 2).mean(0), axis=0)[k] for x in recs]
    U = np.stack(Us, axis=2)                    # (lines, n, experiments)
    Y = np.stack(Ys, axis=2)
    H2 = np.linalg.solve(np.transpose(U, (0, 2, 1)), np.transpose(Y, (0, 2, 1))).transpose(0, 2, 1)
    assert np.allclose(M.H, H2, rtol=1e-9, atol=1e-12 * np.abs(H2).max())


def test_mimo_noise_variance_calibrated_and_channel_identified(plant, tmp_path):
    G = _mimo_system(plant)
    rng = np.random.default_rng(7)
    sos = scipy.signal.butter(4, [0.5, 400], btype="bandpass", fs=FS, output="sos")
    u = [np.column_stack([scipy.signal.sosfilt(sos, rng.standard_normal(30_000)) for _ in range(2)]) for _ in range(2)]
    recs = _mimo_records(G, u, 0.02, 8)
    M = mimo_frf(recs)
    E = mimo_channel(M, 1, 1, "acceleration")
    m = (E.freq_hz > 1) & (E.freq_hz < 300)
    T = discrete_truth(G[1][1], FS, E.freq_hz[m])
    z = np.abs(E.H[m] - T) ** 2 / E.variance[m]
    # |complex Gaussian|^2 / its variance is Exp(1): the mean over the lines is 1 +- 1/sqrt(lines); 0.6 margin
    assert 0.6 < z.mean() < 1.6, z.mean()
    # the CLI: two CSV experiments, channel 1,1 identified as 2 Ga
    paths = []
    for i, r in enumerate(recs):
        p = tmp_path / f"exp{i}.mat"
        scipy.io.savemat(p, {"U": r.inputs, "Y": r.outputs, "fs": FS})
        paths.append(str(p))
    out = tmp_path / "m.json"
    res = run(*paths, "--mimo", "--var", "input=U", "--var", "output=Y", "--channel", "1,1", "--sampling", "zoh",
              "-o", str(out))
    assert res.returncode == 0, res.stderr
    from dualdob.modelfile import load_model

    Ka, wn, xi, Ta = ga_from_rational(plant[1])
    got = load_model(out).Ga.params
    for k, t in (("Ka", 2 * Ka), ("wn", wn), ("xi", xi)):
        lo, hi = got[k].ci95
        assert abs(t - (lo + hi) / 2) <= (hi - lo), (k, t, lo, hi)
    # the same inputs in both experiments, one snapshot each (one period per record): not
    # independent, refused with the condition number (CSV columns by header name)
    never = tmp_path / "never.json"
    n = 1000
    for i in (0, 1):
        np.savetxt(tmp_path / f"dup{i}.csv", np.column_stack([recs[0].inputs[:n], recs[0].outputs[:n]]), delimiter=",",
                   header="u1,u2,y1,y2", comments="")
    line = _bad(run(str(tmp_path / "dup0.csv"), str(tmp_path / "dup1.csv"), "--mimo", "--fs", "5000", "--input-col",
                    "u1,u2", "--output-col", "y1,y2", "--channel", "0,0", "--period", str(n), "-o", str(never)), never)
    assert "not independent" in line and "condition number of U" in line
    line = _bad(run(*paths, "--mimo", "--var", "input=U", "--var", "output=Y", "-o", str(never)), never)
    assert "--channel" in line


# ------------------------------------------------------------------------------------------ closed loop
@pytest.fixture(scope="module")
def closed(plant):
    P = plant[0]
    return P, closed_loop_record(P.Ga, P.Ca, fs_hz=FS, duration_s=20, reference_sd=1.0, noise_sd=1.0, seed=0)


def test_closed_loop_indirect_estimate_unbiased_and_h1_at_its_predicted_bias(closed):
    P, e = closed
    E = indirect_frf(e, coherence_min=0)
    H = estimate_frf(replace(e, reference=None), coherence_min=0)
    sos = scipy.signal.butter(4, [0.5, 500], btype="bandpass", fs=FS, output="sos")
    B2 = np.mean(np.abs(scipy.signal.sosfreqz(sos, worN=1 << 15, fs=FS)[1]) ** 2)
    stats = {}
    for X in (E, H):
        m = (X.freq_hz >= 2) & (X.freq_hz <= 300)
        f = X.freq_hz[m]
        G = discrete_truth(P.Ga, FS, f)
        C = discretize_zoh(P.Ca, FS).response(f)
        # S_nn/S_rr per line: white noise of variance 1 against the band-passed reference of variance 1
        q = 1.0 / (np.abs(scipy.signal.sosfreqz(sos, worN=f, fs=FS)[1]) ** 2 / B2)
        lim = h1_closed_loop_bias(G, C, q)
        v = X.variance[m]
        stats[X.method] = (np.mean(np.abs(X.H[m] - G) ** 2 / v), np.mean(np.abs(X.H[m] - lim) ** 2 / v))
    # eight seeds: indirect vs G 1.05 +- 0.09, H1 vs G 5.8 +- 0.2, H1 vs its biased limit 1.00 +- 0.04;
    # the bounds are 10 spreads wide (and keep H1's bias well apart from the noise)
    assert 0.15 < stats["indirect"][0] < 1.95
    assert stats["h1"][0] > 3.7
    assert 0.6 < stats["h1"][1] < 1.4


def test_closed_loop_cli_with_reference_column_and_sweep_dataset(plant, tmp_path):
    import json

    P = plant[0]
    e = closed_loop_record(P.Ga, P.Ca, fs_hz=FS, duration_s=14, reference_sd=1.0, noise_sd=0.3, seed=5)
    sw = tmp_path / "cl.h5"
    write_sweep(sw, SweepFile({"acceleration": e}))
    out = tmp_path / "m.json"
    # --force: Welch's windowed, overlapping segments correlate neighbouring lines of the indirect
    # estimate, and the acceptance's runs test over frequency reads that as systematic residuals
    # (p ~ 5e-4 at a 4 % median residual here); the estimate itself is checked against the truth below
    p = run(str(sw), "--band-ga", "1-300Hz", "--json", "--force", "-o", str(out))
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["diagnostics"]["frf"]["acceleration"]["method"] == "indirect"
    Ka, wn, xi, Ta = ga_from_rational(P.Ga)
    for k, t in (("Ka", Ka), ("wn", wn), ("xi", xi)):
        lo, hi = doc["Ga"]["params"][k]["ci95"]
        assert abs(t - (lo + hi) / 2) <= (hi - lo), (k, t, lo, hi)
    # the sweep file carries it as the dataset 'reference', read back the same; a CSV as a column
    assert np.array_equal(read_sweep(sw).experiments["acceleration"].reference, e.reference)
    csv = tmp_path / "cl.csv"
    np.savetxt(csv, np.column_stack([e.input, e.output, e.reference])[:20000], delimiter=",", header="u,a,r",
               comments="", fmt="%.12g")
    from dualdob.sysid import read_csv_timeseries

    c = read_csv_timeseries(csv, FS, "u", "a", reference_col="r")
    # %.12g rounds to half a unit of the 12th digit, 5e-12 relative (measured 5.0e-12): rtol 1e-11
    assert np.allclose(c.reference, e.reference[:20000], rtol=1e-11) and estimate_frf(c).method == "indirect"
    # a reference of zeros is refused, naming it
    z = tmp_path / "zero.csv"
    np.savetxt(z, np.column_stack([e.input, e.output, 0 * e.reference])[:4000], delimiter=",", header="u,a,r",
               comments="")
    never = tmp_path / "never.json"
    line = _bad(run(str(z), "--fs", "5000", "--input-col", "u", "--output-col", "a", "--reference-col", "r",
                    "-o", str(never)), never)
    assert "reference channel is zero" in line and "open-loop" in line
    line = _bad(run(str(sw), "--reference-col", "r", "-o", str(never)), never)
    assert "dataset 'reference'" in line


def test_experiment_with_reference_of_wrong_length_refused():
    e = Experiment("acceleration", FS, "noise", input=np.ones(100), output=np.arange(100.0), reference=np.ones(99))
    with pytest.raises(IdentificationError, match="reference has 99 samples"):
        indirect_frf(e)
