"""Simulator: loop against the loop algebra, discretisations against scipy, exact
multi-rate stability against the continuous verdict and against simulation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from dualdob.discretize import discretize_design
from dualdob.loops.algebra import LoopBlocks, loop_response
from dualdob.loops.closedloop import continuous_stability
from dualdob.lti import Rational
from dualdob.platform import Design
from dualdob.sim import SineDisturbance, simulate
from dualdob.sim.loop import build_loop, noise_sequences, run_setup
from dualdob.sim.plant import sampled_plant
from dualdob.sim.stability import multirate_stability

KEYS = {"no_dob": "E0", "acc_dob": "Eacc", "dual_dob": "Edual"}


def fundamental(t: np.ndarray, x: np.ndarray, f: float) -> complex:
    c = np.exp(-2j * np.pi * f * t)
    return complex(x @ c) * 2 / x.size


@pytest.mark.parametrize("structure", ["no_dob", "acc_dob", "dual_dob"])
def test_steady_state_ratio_matches_loop_algebra(platform, structure):
    """Noise off: |th|/|th_d| at 1, 2, 3, 10 Hz within 0.5 dB of |E| (loops.algebra, which models
    the CCD by (latency + 0.5)/ccd_hz and the hold by 0.5/fast_hz). Measured: <= 0.15 dB, <= 1.3 deg."""
    design = platform.design("paper")
    d = None if structure == "no_dob" else design
    E = getattr(loop_response(LoopBlocks.from_platform(platform, d), 2 * np.pi * np.array([1, 2, 3, 10.0])), KEYS[structure])
    T = 12.0
    for f, e in zip([1, 2, 3, 10.0], E):
        r = simulate(platform, d, structure=structure, duration_s=T, disturbance=SineDisturbance(1e-3, f),
                     noise=False, seed=0)
        m = r.t >= T / 2  # 6 s = whole periods at each f
        H = fundamental(r.t[m], r.th[m], f) / fundamental(r.t[m], r.th_d[m], f)
        assert abs(20 * np.log10(abs(H / e))) < 0.5, (structure, f, 20 * np.log10(abs(H / e)))
        assert abs(np.angle(H / e, deg=True)) < 5.0


def _bilinear_resp(g: Rational, fs: float, prewarp_hz: float | None, f: np.ndarray) -> np.ndarray:
    fs_eff = fs if prewarp_hz is None else 2 * np.pi * prewarp_hz / (2 * np.tan(np.pi * prewarp_hz / fs))
    b, a = scipy.signal.bilinear(g.num, g.den, fs=fs_eff)
    return scipy.signal.freqz(b, a, worN=f, fs=fs)[1]


def test_discretisations_against_scipy(platform):
    """Every filter the simulator runs against scipy.signal.bilinear / cont2discrete(zoh) + freqz
    (a tf-domain route, independent of the zpk/sos one): 1e-6 relative."""
    design = platform.design("paper")
    dd = discretize_design(platform, design)
    fast, ccd = platform.rates.fast_hz, platform.rates.ccd_hz
    ff = np.geomspace(0.5, 2000, 40)
    fc = np.geomspace(0.5, 45, 30)
    w_fa = np.sqrt(design.Cfa.den[-1] / design.Cfa.den[0]) / (2 * np.pi)
    cases = [(dd.Ca, platform.Ca, fast, None, ff), (dd.Cv, platform.Cv, fast, None, ff),
             (dd.Cfa, design.Cfa, fast, w_fa, ff), (dd.CfaGa, design.Cfa * platform.Ga_model, fast, w_fa, ff),
             (dd.Cp, platform.Cp, ccd, None, fc), (dd.Cfp, design.Cfp, ccd, 1 / design.Cfp.den[0] / (2 * np.pi), fc)]
    # the sections against the bilinear transform of the whole polynomial: measured at most 1.1e-8
    # relative; 1e-6 is 100x
    for flt, g, fs, pw, f in cases:
        np.testing.assert_allclose(flt.response(f), _bilinear_resp(g, fs, pw, f), rtol=1e-6, err_msg=flt.name)
    # CfpGp = bilinear(Cfp) x zoh(Gp~) x z^-frames (the zoh equivalent is strictly proper).
    num, den, _ = scipy.signal.cont2discrete((platform.Gp_model.num, platform.Gp_model.den), 1 / ccd, method="zoh")
    hz = scipy.signal.freqz(np.squeeze(num), den, worN=fc, fs=ccd)[1]
    ref = _bilinear_resp(design.Cfp, ccd, 1 / design.Cfp.den[0] / (2 * np.pi), fc) * hz
    ref *= np.exp(-2j * np.pi * fc / ccd * platform.model_delay_frames)
    # measured 5.9e-14 (the same product formed two ways); 1e-6, as for the filters above, is far
    # below the error of a wrong hold or delay (a phase of 2 pi f / ccd: > 1e-2 at 0.5 Hz)
    np.testing.assert_allclose(dd.CfpGp.response(fc), ref, rtol=1e-6)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_open_loop_plant_against_scipy_dlsim(platform):
    """u held at 5 kHz -> accelerometer samples equals scipy's ZOH equivalent of Ga (dlsim),
    i.e. the kernel's plant, hold and sampling instants; 1e-9 of the signal scale."""
    fs = platform.rates.fast_hz
    setup = build_loop(platform, None, structure="no_dob", mode="open")
    rng = np.random.default_rng(5)
    u = rng.standard_normal(3000)
    z = np.zeros(u.size)
    out = run_setup(setup, thd=z, wd=z, ad=z, na=z, nw=z, nth=np.zeros(100), u_ext=u)
    num, den, _ = scipy.signal.cont2discrete((platform.Ga.num, platform.Ga.den), 1 / fs, method="zoh")
    _, y = scipy.signal.dlsim((np.squeeze(num), den, 1 / fs), u)
    # measured 4.1e-12 absolute, 1/1600 of this tolerance (1e-9 of the peak, the docstring's figure)
    np.testing.assert_allclose(out[:, 2], y[:, 0], atol=1e-9 * np.max(np.abs(y)))
    np.testing.assert_array_equal(out[:, 1], u)
    # and the angle output against the ZOH equivalent of Ga/s^2
    p = sampled_plant(platform.Ga, fs)
    assert p.cab == pytest.approx(0.0, abs=1e-12)
    g_th = platform.Ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    num, den, _ = scipy.signal.cont2discrete((g_th.num, g_th.den), 1 / fs, method="zoh")
    _, y = scipy.signal.dlsim((np.squeeze(num), den, 1 / fs), u)
    # the double integrator accumulates round-off over 3000 steps; measured 5.2e-13, 1/50 of this
    # tolerance (2.7e-11 of a 2.7e-4 peak)
    np.testing.assert_allclose(out[:, 0], y[:, 0], atol=1e-7 * np.max(np.abs(y)))


def _scaled(design: Design, k: float) -> Design:
    return Design(name=f"{design.name} x{k:g}", Cfa=design.Cfa, Cfp=design.Cfp * k)


def test_multirate_stability_against_continuous(platform):
    """Far from the boundary both verdicts agree: paper design stable, Cfp x60 unstable. For the
    stable design rho = exp(max Re(p) / ccd_hz) of the continuous slow pole, within 1e-4."""
    design = platform.design("paper")
    for d, expect in ((design, True), (_scaled(design, 60.0), False)):
        m = multirate_stability(platform, d)
        c = continuous_stability(LoopBlocks.from_platform(platform, d))
        assert m.stable is expect and c.stable is expect
    m = multirate_stability(platform, design)
    c = continuous_stability(LoopBlocks.from_platform(platform, design))
    # measured 1.6e-8; 1e-4 is 6000x, and below the 2.5e-3 that rho differs from 1
    assert m.spectral_radius == pytest.approx(np.exp(c.max_real_part / platform.rates.ccd_hz), abs=1e-4)
    assert multirate_stability(platform, None).stable
    assert multirate_stability(platform, design, structure="acc_dob").stable


@pytest.mark.parametrize("k", [1.0, 60.0])
def test_monodromy_matches_simulated_growth(platform, k):
    """From a random state, ln|x| grows/decays per CCD frame like ln(rho) (1 %), in the very loop
    simulated (noise and inputs off)."""
    d = _scaled(platform.design("paper"), k)
    m = multirate_stability(platform, d)
    setup = build_loop(platform, d, structure="dual_dob")
    rng = np.random.default_rng(1)
    xs = rng.standard_normal(setup.n_state) * 1e-6
    R = setup.ratio
    frames = 3000 if k == 1.0 else 240   # a second mode near the dominant one needs the longer window
    N = frames * R
    z = np.zeros(N)
    out = run_setup(setup, thd=z, wd=z, ad=z, na=z, nw=z, nth=np.zeros(frames + 1), xs=xs)
    env = np.array([np.max(np.abs(out[i * R:(i + 1) * R, 0])) for i in range(frames)])
    half = frames // 2
    rate = (np.log(env[-1]) - np.log(env[half])) / (frames - 1 - half)
    # measured 8.5e-5 relative (both k); 1 % is > 100x
    assert rate == pytest.approx(np.log(m.spectral_radius), rel=0.01)


def test_noise_models_match_their_datasheet_units(platform):
    """Welch PSD of the accelerometer white noise = N_a^2 (one-sided), gyro rate PSD = 2 N_w^2
    (IEEE-952 ARW), CCD std = centroid_rms, bias random walk variance K^2 t (40 s; each tolerance
    at least 10x the spread over seeds)."""
    fs = platform.rates.fast_hz
    nz = platform.noise
    quiet = platform.with_changes(noise=type(nz)(nz.accel_noise_density, 0.0, nz.gyro_arw, 0.0, nz.ccd_noise_rms))
    na, nw, nth = noise_sequences(quiet, 200_000, 11)
    f, pa = scipy.signal.welch(na, fs=fs, nperseg=4096)
    _, pw = scipy.signal.welch(nw, fs=fs, nperseg=4096)
    band = (f > 10) & (f < 2000)
    # the band means: measured sd 0.35 % over seeds 11-30 (max 0.84 %); 10 % is > 10x the largest,
    # and a one- vs two-sided slip is a factor 2
    assert np.mean(pa[band]) == pytest.approx(nz.accel_noise_density**2, rel=0.1)
    assert np.mean(pw[band]) == pytest.approx(2 * nz.gyro_arw**2, rel=0.1)
    # the std of 4001 frames: measured sd 1.4 % over seeds 11-30 (theory 1 / sqrt(2 n) = 1.1 %); 15 % is 10x
    assert np.std(nth) == pytest.approx(nz.ccd_noise_rms, rel=0.15)
    drift = platform.with_changes(noise=type(nz)(0.0, nz.accel_bias_instability, 0.0, 0.0, 0.0))
    bias = noise_sequences(drift, 200_000, 11)[0]
    # the walk over 50 steps (10 ms) grows by K^2 (50 / fs) in variance: 3999 independent increments,
    # measured sd of their variance 2.5 % over seeds 10-19 (theory sqrt(2 / 3998) = 2.2 %); 25 % is 10x
    inc = np.diff(bias[::50])
    assert np.var(inc) == pytest.approx(nz.accel_bias_instability**2 * (50 / fs), rel=0.25)


def test_saturation_and_quantisation(platform):
    """|u| never exceeds saturation_v; with DAC/ADC bits every command and reading sits on its grid."""
    from dualdob.platform import Actuator

    p = platform.with_changes(actuator=Actuator(saturation_v=10.0, dac_bits=12, adc_bits=16))
    d = p.design("paper")
    dist = SineDisturbance(1e-2, 10.0)  # needs about 27 V linear
    lin = simulate(p, d, structure="dual_dob", duration_s=1.0, disturbance=dist, noise=True, seed=0)
    assert np.max(np.abs(lin.u)) > 20
    r = simulate(p, d, structure="dual_dob", duration_s=1.0, disturbance=dist, noise=True, seed=0,
                 saturation=True, quantization=True)
    assert np.max(np.abs(r.u)) == pytest.approx(10.0)
    lsb_u = 20.0 / 2**12
    # a value on the grid divides to a whole number up to round-off (|k| <= 2^15: below 1e-11);
    # an off-grid value is up to half an LSB (0.5) off
    np.testing.assert_allclose(r.u / lsb_u, np.round(r.u / lsb_u), atol=1e-6)
    lsb_a = 400.0 / 2**16
    np.testing.assert_allclose(r.a_m / lsb_a, np.round(r.a_m / lsb_a), atol=1e-6)
