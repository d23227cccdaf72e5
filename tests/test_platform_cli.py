"""Platform loader, analyze command, margins and stability verdicts."""

from __future__ import annotations

import json
import subprocess
import sys

import control
import numpy as np
import pytest
import scipy.signal

from dualdob.errors import PlatformFileError
from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.loops.closedloop import continuous_stability
from dualdob.loops.margins import margins_from_response
from dualdob.lti import Rational
from dualdob.platform import load_platform, reference_platform_path

from .conftest import run_cli_inprocess as run_cli


def run_cli_subprocess(*args: str) -> subprocess.CompletedProcess:
    """The real console experience (interpreter start-up, exit status) for a few checks."""
    return subprocess.run([sys.executable, "-m", "dualdob", *args], capture_output=True, text=True)


REF = reference_platform_path().read_text()


def test_reference_platform_values(platform):
    assert platform.rates.fast_hz == 5000 and platform.rates.ccd_hz == 100
    assert platform.rates.ccd_latency_frames == 2 and platform.rates.ratio == 50
    np.testing.assert_allclose(platform.Cv.num, [200.0, 1000.0])  # 2000 x 0.5 (0.2 s + 1)
    np.testing.assert_allclose(sorted(platform.Ga.poles().real), [-2856.68, -14.516, -14.516], rtol=1e-4)
    assert set(platform.designs) == {"paper"}
    assert platform.delay_s == pytest.approx(0.025)


@pytest.mark.parametrize(
    "old,new,needle",
    [
        ("fast_hz = 5000.0", "fast_hz = -5000.0", "rates.fast_hz"),
        ("ccd_hz = 100.0 ", "ccd_hz = \"fast\" ", "rates.ccd_hz"),
        ("ccd_latency_frames = 2", "ccd_latency_frames = 1.5", "ccd_latency_frames"),
        ("[controllers.Cp]", "[controllers.Cq]", "Cp"),
        ("num = [19.0, 5.0]", "num = [1.0, 19.0, 5.0]", "improper"),
        ("den = [1.0, 600.0, 63165.0]", "den = [1.0, -600.0, 63165.0]", "unstable"),
        ("noise_density = 2.0e-3", "noise_density = \"x\"", "noise_density"),
        ("fast_hz = 5000.0", "fast_hz = 5050.0", "whole number"),
        ("[plant.Ga]", "[plant.Gx]", "Ga"),
    ],
)
def test_malformed_platform_errors(tmp_path, old, new, needle):
    assert old in REF
    p = tmp_path / "bad.toml"
    p.write_text(REF.replace(old, new, 1))
    with pytest.raises(PlatformFileError, match=needle):
        load_platform(p)
    r = run_cli("analyze", "--platform", str(p))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr and str(p) in r.stderr


def test_platform_not_toml(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("this is [not toml")
    r = run_cli("analyze", "--platform", str(p))
    assert r.returncode == 2 and "TOML" in r.stderr


@pytest.mark.parametrize("freqs", ["", "1,-2", "abc", "1,2600", "0"])
def test_bad_freqs(freqs):
    r = run_cli("analyze", "--freqs", freqs)
    assert r.returncode == 2 and "--freqs" in r.stderr and r.stderr.count("\n") == 1


def test_unknown_design():
    r = run_cli_subprocess("analyze", "--design", "nonexistent")
    assert r.returncode == 2 and "no design named" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_analyze_json_matches_independent_computation():
    """analyze --json agrees with a computation from its own blocks and
    delay_s to 0.01 dB (scipy.signal.freqs per block, the formulas of DESIGN.md §2)."""
    r = run_cli("analyze", "--json", "--freqs", "1,2,3,5,10,20")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("freqs_hz", "E0_db", "Eacc_db", "Edual_db", "delay_s", "stable", "small_gain_max", "acc_dob_max", "blocks"):
        assert key in out
    w = hz_to_rad(out["freqs_hz"])
    H = {k: scipy.signal.freqs(v["num"], v["den"], worN=w)[1] for k, v in out["blocks"].items()}
    s = 1j * w
    Ga = H["Ga"] * np.exp(-s * out["plant_delay_s"])
    D, Dm = np.exp(-s * out["delay_s"]), np.exp(-s * out["model_delay_s"])
    A = 1 + Ga * H["Ca"] + (Ga - H["Ga_model"]) * H["Cfa"] + Ga * H["Ca"] * H["Cv"] / s
    B = Ga * H["Ca"] * H["Cv"] / s**2
    Da = 1 - H["Ga_model"] * H["Cfa"]
    Dp = 1 - H["Gp_model"] * Dm * H["Cfp"]
    E0 = 1 / (1 + Ga * H["Ca"] + Ga * H["Ca"] * H["Cv"] / s + H["Cp"] * D * Ga * H["Ca"] * H["Cv"] / s**2)
    Eacc = Da / (A + H["Cp"] * D * B)
    Ed = Da * Dp / (A * Dp + (H["Cp"] + H["Cfp"]) * D * B)
    # measured 7e-15 dB (the same closed forms in float64 on both sides); 0.01 dB is far above that
    # and far below the error of a missing term or delay
    for name, ref in (("E0_db", E0), ("Eacc_db", Eacc), ("Edual_db", Ed)):
        np.testing.assert_allclose(out[name], 20 * np.log10(np.abs(ref)), atol=0.01)
    assert out["stable"] is True
    # the paper's peak to 4 digits; measured 2.0e-5 off, 0.005 is 250x that
    assert out["acc_dob_max"]["value"] == pytest.approx(1.522, abs=0.005)


def test_analyze_text_and_plot(tmp_path):
    png = tmp_path / "rej.png"
    r = run_cli("analyze", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert "STABLE" in r.stdout and "|Edual| dB" in r.stdout
    assert png.stat().st_size > 10_000
    assert not list(tmp_path.glob(".rej*"))  # no temporary left behind


def test_version_and_help():
    r = run_cli_subprocess("--version")
    assert r.returncode == 0 and "0.1.0" in r.stdout
    r = run_cli("analyze", "--help")
    assert r.returncode == 0 and "Example" in r.stdout


def test_margins_against_python_control():
    """On rational loops without delay, our grid margins equal control.stability_margins."""
    s = control.tf("s")
    for L in (4 / (s * (s + 1) * (s + 2)), 10 * (s + 1) / (s * (0.1 * s + 1) * (0.05 * s + 1) * (0.01 * s + 1))):
        gm, pm, _, wpc, wgc, _ = control.stability_margins(L)
        f = np.logspace(-3, 4, 20000)
        m = margins_from_response(f, np.asarray(L(2j * np.pi * f)))
        # the grid steps by a factor 10^(7/20000) (8e-4 relative), so a crossing read off it without
        # interpolation is within rel 1e-3; measured (interpolated) 3.5e-8 rel, 2.4e-6 deg, 5.9e-7 dB:
        # the angle and dB tolerances are > 1e4x those
        assert m.phase_margin_deg == pytest.approx(pm, abs=0.05)
        assert m.gain_crossover_hz == pytest.approx(wgc / (2 * np.pi), rel=1e-3)
        if np.isfinite(gm):
            assert m.gain_margin_db == pytest.approx(20 * np.log10(gm), abs=0.02)
            assert m.phase_crossover_hz == pytest.approx(wpc / (2 * np.pi), rel=1e-3)


def test_stability_flips_with_cfp_gain_and_small_gain_implies_stable(platform):
    """Small-gain ratio < 1 everywhere implies stability (with P0 stable); a large Cfp
    gain must eventually destabilise, and the verdict agrees with a growing simulation."""
    paper = platform.design("paper")
    verdicts = []
    for k in (0.5, 1, 2, 5, 20, 60):
        b = LoopBlocks.from_platform(platform, paper).with_(Cfp=paper.Cfp * k)
        sg = loop_response(b, hz_to_rad(np.logspace(-2, np.log10(2500), 3000))).small_gain_p.max()
        st = continuous_stability(b)
        if sg < 1:
            assert st.stable
        verdicts.append(st.stable)
    assert verdicts[0] and not verdicts[-1]


def test_free_integrator_in_observer_is_unstable(platform):
    """A Cfp without its zero at s = 0 leaves Gp~'s integrator free in the observer."""
    b = LoopBlocks.from_platform(platform, platform.design("paper")).with_(
        Cfp=Rational(np.array([0.6]), np.array([0.0193, 1.0])))
    assert not continuous_stability(b).stable


@pytest.mark.parametrize("args", [
    ["tune", "--plot", "x.txt"],
    ["tune", "--plot", "nofolder/x.png"],
    ["analyze", "--plot", "x.txt"],
    ["verify", "--paper", "--plot", "x.txt"],
    ["simulate", "sweep", "--seed", "-1"],
    ["verify", "--paper", "--seed", "-1"],
    ["export", "--paper", "--target", "xml"],
    ["analyze", "--no-such-option"],
])
def test_bad_options_one_line_exit_2_nothing_written(tmp_path, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    r = run_cli(*args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("dualdob: error:"), r.stderr
    assert list(tmp_path.iterdir()) == []   # no design.json, sweep.h5, image or temporary left
