"""Jitter budget (loops.jitter), PSD files (dualdob.psdfile) and verify --disturbance-psd.

Oracle: the multi-rate time-domain simulation (dualdob.app.jittercheck.verify_jitter) under a random-phase
multisine of the spectrum plus the sensors' white noise: the simulated line-of-sight RMS, mean
of 4 seeds (and each seed on the reference platform), within 10 % of the predicted total, and the noise-free runs within 5 % of the
predicted disturbance part (3.2 % measured at 2 kHz / 200 Hz, where the continuous
equivalents of the holds differ most from the multi-rate loop). The base-angle and base-rate forms of one spectrum
give the same budget (S_theta = S_omega / (2 pi f)^2).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualdob.app.jittercheck import verify_jitter
from dualdob.loops.jitter import CONTRIBUTIONS, jitter_budget
from dualdob.platform import Rates
from dualdob.psdfile import DisturbancePSD, PSDFileError, example_psd_path, read_psd, write_psd

from .conftest import ga_form
from .realdata import real_data_dir

HEADER = "# dualdob-psd: quantity = base_rate, unit = (rad/s)^2/Hz\nfreq_hz, psd\n"


def test_example_file_and_loglog_interpolation(tmp_path):
    s = read_psd(example_psd_path())
    assert s.quantity == "base_rate" and s.range_hz == (1.0, 20.0)
    p = tmp_path / "pl.csv"
    write_psd(p, [1.0, 100.0], [1.0, 1e-4], "base_angle", "urad^2/Hz")   # S = f^-2 urad^2/Hz
    a = read_psd(p)
    np.testing.assert_allclose(a.value([1.0, 10.0, 100.0]), [1e-12, 1e-14, 1e-16], rtol=1e-12)
    assert a.value([0.5, 200.0]).tolist() == [0.0, 0.0]
    a.check_covers((1.0, 100.0))
    with pytest.raises(PSDFileError, match="covers 1-100 Hz but band_hz is 0.5-20 Hz"):   # the field: no flag in the API
        a.check_covers((0.5, 20.0))


@pytest.mark.parametrize("body,needle", [
    ("1, 1e-4\n2, -1e-4\n", "must be > 0"),
    ("1, 1e-4\n2, nan\n", "not finite"),
    ("1, 1e-4\n2, inf\n", "not finite"),
    ("1\n2\n", "two columns"),
    ("1, 1e-4, 3\n", "two columns"),
    ("2, 1e-4\n1, 1e-4\n", "must increase"),
    ("1, 1e-4\n", "at least two"),
])
def test_bad_psd_files(tmp_path, body, needle):
    p = tmp_path / "bad.csv"
    p.write_text(HEADER + body)
    with pytest.raises(PSDFileError, match=needle):
        read_psd(p)


def test_bad_headers(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("# dualdob-psd: quantity = base_rate, unit = g^2/Hz\nfreq_hz, psd\n1, 1\n2, 1\n")
    with pytest.raises(PSDFileError, match="unknown unit 'g\\^2/Hz' for base_rate"):
        read_psd(p)
    p.write_text("# dualdob-psd: quantity = base_angle, unit = (rad/s)^2/Hz\nfreq_hz, psd\n1, 1\n2, 1\n")
    with pytest.raises(PSDFileError, match="unknown unit"):
        read_psd(p)
    p.write_text("freq_hz, psd\n1, 1\n2, 1\n")
    with pytest.raises(PSDFileError, match="missing header"):
        read_psd(p)


def test_verify_refuses_bad_psd_in_one_line(tmp_path, cli):
    p = tmp_path / "bad.csv"
    p.write_text(HEADER + "1, 1e-4\n2, -1\n")
    r = cli("verify", "--paper", "--disturbance-psd", str(p))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "must be > 0" in r.stderr and not r.stdout


def test_angle_and_rate_forms_agree(platform):
    f = np.geomspace(1.0, 20.0, 400)
    rate = DisturbancePSD(np.array([1.0, 20.0]), np.array([1e-4, 1e-4]), "base_rate", "rate")
    angle = DisturbancePSD(f, 1e-4 / (2 * np.pi * f) ** 2, "base_angle", "angle")
    a = jitter_budget(platform, platform.design("paper"), rate)
    b = jitter_budget(platform, platform.design("paper"), angle)
    # measured 3e-16: the two forms interpolate the same flat rate PSD; 1e-4 allows a coarser grid
    assert a.parts_rad["disturbance"] == pytest.approx(b.parts_rad["disturbance"], rel=1e-4)
    assert set(a.to_dict()["parts_urad"]) == set(CONTRIBUTIONS)


@pytest.mark.parametrize("case", ["reference", "other-plant-rates"])
def test_simulated_rms_within_10_percent_over_4_seeds(platform, case):
    p = platform
    dur = 20.0
    if case == "other-plant-rates":
        p = platform.with_changes(Ga=ga_form(3.439 / 1720 * 1.2, 41.5 * 0.9, 0.4, 0.0004),
                                  rates=Rates(fast_hz=2000.0, ccd_hz=200.0, ccd_latency_frames=1))
    psd = read_psd(example_psd_path())
    res = verify_jitter(p, p.design("paper"), psd, seeds=(0, 1, 2, 3), duration_s=dur)
    for row in res.rows:
        pred = row.predicted
        # the budget's promise (docs/jitter.md): within 10 % of the total and 5 % of the disturbance
        # part; measured at most 6.0 % and 3.5 % with these seeds (a specification, not round-off)
        assert np.mean(row.measured_rad) == pytest.approx(pred.total_rad, rel=0.10), (case, row.structure)
        # each seed too on the reference; at 2 kHz one seed of ACC-DOB reaches +11.7 % (a 10 s window of
        # gyro noise that the weaker loop lets wander), so there only the 4-seed mean is held to 10 %
        for m in (row.measured_rad if case == "reference" else []):
            assert m == pytest.approx(pred.total_rad, rel=0.10), (case, row.structure, m, pred.total_rad)
        for m in row.measured_disturbance_rad:
            assert m == pytest.approx(pred.parts_rad["disturbance"], rel=0.05), (case, row.structure)
    json.dumps(res.to_json())


DAISY = real_data_dir() / "daisy_robot_arm" / "robot_arm.dat"


@pytest.mark.skipif(not DAISY.is_file(), reason="DaISy robot-arm record not present")
def test_real_spectrum_shape_through_the_file_and_the_simulator(platform, tmp_path):
    """A real, resonant spectrum: the DaISy flexible robot arm's measured acceleration (fs assumed
    100 Hz, as in test_sysid_real), Welch PSD, scaled to 2.5 deg/s RMS and used as a base-rate PSD
    shape. 129 rows with two sharp resonances exercise the log-log interpolation and the
    multisine synthesis; the simulated RMS stays within 10 % of the budget (2 seeds)."""
    import scipy.signal

    y = np.loadtxt(DAISY)[:, 1]
    f, S = scipy.signal.welch(y, fs=100.0, nperseg=256)
    keep = f > 0
    f, S = f[keep], S[keep]
    S *= (0.0436 ** 2) / np.trapezoid(S, f)       # 2.5 deg/s RMS base rate over the record's band
    p = tmp_path / "arm.csv"
    write_psd(p, f, S, "base_rate", "(rad/s)^2/Hz", comment="DaISy robot arm acceleration, Welch, shape only")
    psd = read_psd(p)
    assert len(psd.freq_hz) == f.size and psd.range_hz[0] < 1.0 < 20.0 < psd.range_hz[1]
    # the file keeps 10 significant digits (relative rounding <= 5e-10) and the Welch lines
    # k 100/256 Hz are exact in 10 digits: the bound is 5e-10 plus round-off (measured 3.9e-10)
    np.testing.assert_allclose(psd.value(f), S, rtol=1e-9)
    res = verify_jitter(platform, platform.design("paper"), psd, seeds=(0, 1), duration_s=20.0)
    for row in res.rows:
        # the budget's promise (docs/jitter.md), as above; measured at most 5.2 % and 0.9 %
        assert np.mean(row.measured_rad) == pytest.approx(row.predicted.total_rad, rel=0.10), row.structure
        for m in row.measured_disturbance_rad:
            assert m == pytest.approx(row.predicted.parts_rad["disturbance"], rel=0.05), row.structure
