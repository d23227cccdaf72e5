"""The periodic (multisine) FRF estimator: full, odd-odd and sparse designs, the real FdiTools
records, and the distortion levels at the empty lines."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
import scipy.signal

from dualdob.excite.design import design_multisine
from dualdob.excite.lines import line_grid
from dualdob.sweepfile import Experiment
from dualdob.sysid.distortion import summarise_distortion
from dualdob.sysid.frf import estimate_frf

from .realdata import real_data_dir

FDI = real_data_dir() / "fditools_twomass"


def _record(kind: str, family: str, band: tuple[float, float], rms: float, periods: int = 4, seed: int = 0):  # noqa: ANN202
    fs = 1000.0
    g = line_grid(band, fs, period_s=0.5, family=family)
    e = design_multisine(g, 1.0, kind=kind, periods=periods + 1, seed=seed)
    u = e.signal * rms / np.sqrt(np.mean(e.x ** 2))
    b, a = scipy.signal.butter(2, 0.2)
    y = scipy.signal.lfilter(b, a, u)[g.period_samples:]             # drop the first period (transient)
    u = u[g.period_samples:]
    y = y + 1e-4 * np.random.default_rng(seed).normal(size=y.size)
    truth = scipy.signal.freqz(b, a, worN=g.freq_hz, fs=fs)[1]
    return g, Experiment("acceleration", fs, "multisine", u, y), truth


def test_full_multisine_every_bin_is_estimated() -> None:
    # 0.3 V rms, every bin from df to just below Nyquist excited: the median bin is itself excited
    g, ex, H = _record("multisine", "full", (2.0, 498.0), 0.3)
    E = estimate_frf(ex, period_samples=g.period_samples)
    assert np.array_equal(np.round(E.freq_hz / g.df_hz).astype(int), g.bins)
    big = np.abs(H) > 0.1          # where the 1e-4 output noise is < 1e-3 of the line
    assert np.max(np.abs(E.H - H)[big] / np.abs(H[big])) < 1e-2
    # everywhere the error is the stated noise: E|e|^2/var = (P-1)/(P-3) = 1.5 for a variance from P = 4
    # periods; the mean over 249 lines has sd ~0.2
    assert 0.8 < np.mean(np.abs(E.H - H) ** 2 / E.variance) < 2.5
    assert E.distortion is None                                  # no empty bin inside the band


def test_odd_odd_lines_found_without_the_design_and_no_distortion_on_a_linear_system() -> None:
    g, ex, H = _record("odd-odd", "odd-odd", (2.0, 300.0), 0.3, periods=8)
    E = estimate_frf(ex, period_samples=g.period_samples)
    assert np.array_equal(np.round(E.freq_hz / g.df_hz).astype(int), g.bins)
    s = summarise_distortion(E.distortion)
    assert set(s.kinds) == {"odd", "even"} and not s.dominates


def test_designed_bins_override_detection() -> None:
    g, ex, _ = _record("multisine", "full", (2.0, 200.0), 0.3)
    from dataclasses import replace

    sub = g.bins[::3]
    E = estimate_frf(replace(ex, period_samples=g.period_samples, excited_bins=sub))
    assert np.array_equal(np.round(E.freq_hz / g.df_hz).astype(int), sub)


@pytest.mark.skipif(not FDI.is_dir(), reason=f"real data not found at {FDI}")
@pytest.mark.parametrize("name, lines", [("A", np.arange(11, 251)), ("B", np.arange(13, 250, 4))])
def test_real_fditools_lines_from_the_measured_current(name: str, lines: np.ndarray) -> None:
    # the source's designs: A every 1 Hz line 11-250 Hz, B odd-odd 13, 17, ..., 249 Hz (README);
    # the measured q-axis current carries noise at every bin, the estimator must find exactly these
    d = scipy.io.loadmat(FDI / f"MultisineType{name}.mat", squeeze_me=True)
    ex = Experiment("acceleration", 2500.0, "multisine", d["iq_adx"][2500:], d["theta_mx"][2500:])
    E = estimate_frf(ex, period_samples=2500)
    assert np.array_equal(np.round(E.freq_hz).astype(int), lines)
    if name == "B":
        s = summarise_distortion(E.distortion)
        # the motor bench is not linear at this level: both odd and even products stand above the
        # noise (measured 21 and 15 dB), some 40 dB below the output lines
        assert s.kinds["odd"].dominates and s.kinds["even"].dominates
        assert s.distortion_below_signal_db > 20
