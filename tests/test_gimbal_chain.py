"""The bundled second platform end to end: a motor with a flexible load at 2 kHz / 50 Hz.

simulate sweep -> identify -> tune -> verify -> export -> report, each by the command a user
types, and the tuned dual DOB against the three loops on the platform's true plant: by
python-control's interconnected diagram (frequency domain) and by the multi-rate simulation
(time domain).
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from dualdob.designfile import load_design
from dualdob.discretize import discretize_design
from dualdob.loops.algebra import LoopBlocks, hz_to_rad
from dualdob.platform import load_platform, reference_platform_path
from dualdob.sim.experiments import default_sweep_ranges_hz
from dualdob.sim.plant import sampled_plant
from dualdob.sweepfile import read_sweep

from .conftest import run_cli_inprocess as run_cli
from .test_diskmargin import _broken_loop

GIMBAL = reference_platform_path().with_name("gimbal_platform.toml")


def _sampled_error(g, dd, f_hz: float, *, dual: bool) -> complex:  # noqa: ANN001
    """Line-of-sight error per unit base angle at ``f_hz`` [Hz] with the fast loops exactly sampled.

    The continuous loop algebra takes the command hold as a half-sample delay. The gimbal's Ga has
    relative degree 1 (a pole at 3.3 kHz, above the 1 kHz Nyquist frequency), so the sampled
    acceleration's aliases add a lag that delay leaves out: 0.40 ms at 0.5-10 Hz (measured against
    Ga e^{-s T/2}). The base motion's own acceleration, sensed without it, no longer cancels in the
    acceleration loop's gain (about 470), and the algebra misses the three loops' error by 1.4-1.6 dB
    (measured 0.5-10 Hz). Here the plant is its exact ZOH equivalent at the fast
    rate (u_k to angle, rate, acceleration at t_k), every filter its discrete response (each at its
    rate), and only the CCD path (1 frame latency + the frame hold) a continuous delay D. Solving
    u (1 - CfaGa) = Ca (Cv (v - w_m) - a_m) - Cfa a_m and v (1 - CfpGp) = -(Cp + Cfp) D th for
    th = th_p + th_d gives E = (alpha - Gth gamma) / (alpha + Gth Ca Cv kappa).

    Parameters
    ----------
    g : Platform
    dd : DiscreteDesign
        The design's discrete filters (:func:`dualdob.discretize.discretize_design`).
    f_hz : float
        Base-motion frequency [Hz].
    dual : bool
        Both observers on (else the three loops).

    Returns
    -------
    complex
        ``th / th_d`` [rad/rad] at ``f_hz``.
    """
    sp = sampled_plant(g.Ga, g.rates.fast_hz, g.Ga_delay_s)
    s = 1j * float(hz_to_rad(f_hz))
    zI_A = np.exp(s / g.rates.fast_hz) * np.eye(len(sp.Ad)) - sp.Ad
    Gth, Gw, Gad = sp.cvec @ np.linalg.solve(zI_A, sp.Bd)
    Ca, Cv, Cp = (complex(c.response([f_hz])[0]) for c in (dd.Ca, dd.Cv, dd.Cp))
    Cfa, CfaGa, Cfp, CfpGp = ((complex(c.response([f_hz])[0]) for c in (dd.Cfa, dd.CfaGa, dd.Cfp, dd.CfpGp))
                              if dual else (0.0,) * 4)
    alpha = 1 - CfaGa + (Ca + Cfa) * Gad + Ca * Cv * Gw
    gamma = Ca * Cv * s + (Ca + Cfa) * s ** 2
    kappa = (Cp + Cfp) * np.exp(-s * g.delay_s) / (1 - CfpGp)
    return (alpha - Gth * gamma) / (alpha + Gth * Ca * Cv * kappa)


def test_default_sweep_ranges_follow_the_rate():
    assert default_sweep_ranges_hz(load_platform()) == ((1.0, 1000.0), (1.0, 100.0))   # the paper's at 5 kHz
    (a0, a1), (v0, v1) = default_sweep_ranges_hz(load_platform(GIMBAL))
    assert (a0, v0) == (1.0, 1.0) and a1 == pytest.approx(400.0) and v1 == pytest.approx(40.0)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")   # the oracle's realisation of the blocks
def test_gimbal_chain_from_sweep_to_report_beats_its_three_loops(tmp_path, gimbal_identified):
    P = ["--platform", str(GIMBAL)]
    sweep, model, design = tmp_path / "sweep.h5", tmp_path / "model.json", tmp_path / "design.json"
    # `simulate sweep --platform gimbal_platform.toml --quiet` and `identify sweep.h5 --ga-form auto`:
    # the session's run of those two commands (tests/conftest.py), copied into this folder
    shutil.copy(gimbal_identified.sweep, sweep)
    shutil.copy(gimbal_identified.model, model)
    sw = read_sweep(sweep)
    # the default ranges stay below the 1 kHz Nyquist frequency and span the 54/76 Hz pair
    assert sw.experiments["acceleration"].step_freq.max() == pytest.approx(400.0)
    assert sw.experiments["velocity"].step_freq.max() == pytest.approx(40.0)

    doc = json.loads(model.read_text())
    assert doc["platform"]["name"] == "gimbal"
    # the motor's anti-resonance and resonance [rad/s], from gimbal_platform.toml's Ga: 341.0 and 479.8;
    # a noise error of 1e-3 relative is 20x the 95 % intervals identify reports on this sweep
    g = load_platform(GIMBAL)
    zp = np.sort(np.abs(np.concatenate([g.Ga.zeros(), g.Ga.poles()])))[:4:2]
    fitted = np.array([doc["Ga"]["params"][k]["value"] for k in ("wz1", "wp1")])
    np.testing.assert_allclose(fitted, zp, rtol=1e-3)

    r = run_cli("tune", "--model", str(model), *P, "--starts", "1", "-o", str(design))
    assert r.returncode == 0, r.stderr
    tuned = json.loads(design.read_text())
    assert tuned["stability"]["stable"]

    # frequency domain on the TRUE plant (the platform's Ga, not the fitted Ga~): sensitivities at u
    # of python-control's interconnection (Pade-6 delays; their error at 20 Hz is below 1e-4 dB)
    d = load_design(design)
    s = 1j * hz_to_rad(np.logspace(0, np.log10(20), 200))
    S_dual = 1 / (1 + _broken_loop(LoopBlocks.from_platform(g, d), "u", 6)(s))
    S_0 = 1 / (1 + _broken_loop(LoopBlocks.from_platform(g, None), "u", 6)(s))
    imp = 20 * np.log10(np.abs(S_dual / S_0))
    assert imp.mean() < -15.0 and imp.max() < -10.0       # measured -19.7 dB mean, -15.8 dB worst in band

    # settled: each structure's slowest mode (Cp's lag) decays by 0.9917 per 20 ms frame (their
    # multi-rate spectral radius), so after the 20 s discarded it is 0.9917**1000 = 2e-4 of its start;
    # measured 6e-5 dB from doubling the run
    r = run_cli("verify", str(design), *P, "--no-noise", "--freqs", "2,10", "--duration", "40", "--json")
    assert r.returncode == 0, r.stderr
    (tmp_path / "verify.json").write_text(r.stdout)
    rows = json.loads(r.stdout)["rows"]
    dd = discretize_design(g, d)
    for row in rows:
        f = row["freq_hz"]
        want = 20 * np.log10(np.abs(_sampled_error(g, dd, f, dual=True) / _sampled_error(g, dd, f, dual=False)))
        got = 20 * np.log10(row["rms"]["dual_dob"] / row["rms"]["no_dob"])
        # the oracle's one approximation is the CCD frame hold taken as its half-frame delay, leaving out
        # its droop sinc(f T); tolerance that droop plus 0.1 dB: 40x the measured gap at 2 Hz (0.003 dB),
        # 10x at 10 Hz (0.07 dB)
        tol = 0.1 + abs(20 * np.log10(np.sinc(f / g.rates.ccd_hz)))
        assert got < -15.0 and got == pytest.approx(want, abs=tol)

    r = run_cli("export", str(design), *P, "-o", str(tmp_path / "coeffs.h"))
    assert r.returncode == 0, r.stderr
    assert "DUALDOB_FAST_HZ" in (tmp_path / "coeffs.h").read_text()
    r = run_cli("report", "--dir", str(tmp_path), "--sweep", str(sweep), *P, "-o", str(tmp_path / "report.html"))
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "report.html").read_text()
    assert "gimbal" in html and "tuned" in html
