"""The bundled second platform end to end: a motor with a flexible load at 2 kHz / 50 Hz.

simulate sweep -> identify -> tune -> verify -> export -> report, each by the command a user
types, and the tuned dual DOB against the three loops on the platform's true plant: by
python-control's interconnected diagram (frequency domain) and by the multi-rate simulation
(time domain).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualdob.designfile import load_design
from dualdob.loops.algebra import LoopBlocks, hz_to_rad
from dualdob.platform import load_platform, reference_platform_path
from dualdob.sim.experiments import default_sweep_ranges_hz
from dualdob.sweepfile import read_sweep

from .conftest import run_cli_inprocess as run_cli
from .test_diskmargin import _broken_loop

GIMBAL = reference_platform_path().with_name("gimbal_platform.toml")


def test_default_sweep_ranges_follow_the_rate():
    assert default_sweep_ranges_hz(load_platform()) == ((1.0, 1000.0), (1.0, 100.0))   # the paper's at 5 kHz
    (a0, a1), (v0, v1) = default_sweep_ranges_hz(load_platform(GIMBAL))
    assert (a0, v0) == (1.0, 1.0) and a1 == pytest.approx(400.0) and v1 == pytest.approx(40.0)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")   # the oracle's realisation of the blocks
def test_gimbal_chain_from_sweep_to_report_beats_its_three_loops(tmp_path):
    P = ["--platform", str(GIMBAL)]
    sweep, model, design = tmp_path / "sweep.h5", tmp_path / "model.json", tmp_path / "design.json"
    r = run_cli("simulate", "sweep", *P, "--quiet", "-o", str(sweep))
    assert r.returncode == 0, r.stderr
    sw = read_sweep(sweep)
    # the default ranges stay below the 1 kHz Nyquist frequency and span the 54/76 Hz pair
    assert sw.experiments["acceleration"].step_freq.max() == pytest.approx(400.0)
    assert sw.experiments["velocity"].step_freq.max() == pytest.approx(40.0)

    r = run_cli("identify", str(sweep), *P, "--ga-form", "auto", "-o", str(model))
    assert r.returncode == 0, r.stderr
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

    r = run_cli("verify", str(design), *P, "--no-noise", "--freqs", "2,10", "--duration", "6", "--json")
    assert r.returncode == 0, r.stderr
    (tmp_path / "verify.json").write_text(r.stdout)
    rows = json.loads(r.stdout)["rows"]
    for row in rows:
        # time domain vs frequency domain: the RMS ratio of the multi-rate simulation against
        # |E_dual/E_0| of the interconnection; measured 0.15 dB at 10 Hz but 1.8 dB at 2 Hz (-18.2
        # against -20.0 dB; with a 20 s run -21.4 dB: a slow transient, not round-off), so 2 dB is
        # a bound on that transient more than an error bound; it still fails a design that does not reject
        f = row["freq_hz"]
        sf = 1j * hz_to_rad(np.array([f]))
        want = 20 * np.log10(np.abs(1 + _broken_loop(LoopBlocks.from_platform(g, None), "u", 6)(sf))
                             / np.abs(1 + _broken_loop(LoopBlocks.from_platform(g, d), "u", 6)(sf)))[0]
        got = 20 * np.log10(row["rms"]["dual_dob"] / row["rms"]["no_dob"])
        assert got < -15.0 and got == pytest.approx(want, abs=2.0)

    r = run_cli("export", str(design), *P, "-o", str(tmp_path / "coeffs.h"))
    assert r.returncode == 0, r.stderr
    assert "DUALDOB_FAST_HZ" in (tmp_path / "coeffs.h").read_text()
    r = run_cli("report", "--dir", str(tmp_path), "--sweep", str(sweep), *P, "-o", str(tmp_path / "report.html"))
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "report.html").read_text()
    assert "gimbal" in html and "tuned" in html
