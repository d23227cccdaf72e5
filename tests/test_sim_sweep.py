"""Simulated sweeps: FRFs against the true plant, truth, reproducibility, the CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.signal

from dualdob.cli.main import main
from dualdob.gaform import factor_ga
from dualdob.sim.experiments import sweep_experiments
from dualdob.sweepfile import read_sweep, write_sweep
from dualdob.velocity import velocity_object

from .conftest import ga_form


def step_frf(e) -> tuple[np.ndarray, np.ndarray]:
    """Per-step sine correlation over each analysis window."""
    H = []
    for f, a, b in zip(e.step_freq, e.step_start, e.step_stop):
        c = np.exp(-2j * np.pi * f * np.arange(a, b) / e.fs_hz)
        H.append((e.output[a:b] @ c) / (e.input[a:b] @ c))
    return e.step_freq, np.array(H)


@pytest.fixture(scope="module")
def clean_sweep(platform):
    return sweep_experiments(platform, noise=False, seed=0)


def test_acceleration_frf_reproduces_true_ga(platform, clean_sweep):
    """Noise-free stepped sine, 2-500 Hz: the FRF is the true Ga with the DAC's half-sample hold,
    Ga(jw) exp(-jw T/2) (the plant the loop algebra uses), within 0.2 dB and 2 deg; and it is the
    exact ZOH equivalent of Ga (scipy cont2discrete) within 0.02 dB / 0.2 deg over 1-1000 Hz."""
    f, H = step_frf(clean_sweep.experiments["acceleration"])
    fs = platform.rates.fast_hz
    w = 2 * np.pi * f
    ref = platform.Ga(1j * w) * np.exp(-1j * w * platform.hold_delay_s)
    m = (f >= 2) & (f <= 500)
    assert m.sum() >= 20
    r = H[m] / ref[m]
    assert np.max(np.abs(20 * np.log10(np.abs(r)))) < 0.2
    assert np.max(np.abs(np.angle(r, deg=True))) < 2.0
    num, den, _ = scipy.signal.cont2discrete((platform.Ga.num, platform.Ga.den), 1 / fs, method="zoh")
    hz = scipy.signal.freqz(np.squeeze(num), den, worN=f, fs=fs)[1]
    r = H / hz
    assert np.max(np.abs(20 * np.log10(np.abs(r)))) < 0.02
    assert np.max(np.abs(np.angle(r, deg=True))) < 0.2


def test_velocity_frf_matches_true_object(platform, clean_sweep):
    """Velocity experiment (loops closed) against Gv with the fast hold in the loop
    (Ga -> Ga exp(-s T/2)): 0.2 dB / 2 deg over 1-100 Hz."""
    f, H = step_frf(clean_sweep.experiments["velocity"])
    s = 2j * np.pi * f
    ga = platform.Ga(s) * np.exp(-s * platform.hold_delay_s)
    L1 = ga * platform.Ca(s)
    gv_h = (L1 * platform.Cv(s) / s) / (1 + L1 + L1 * platform.Cv(s) / s)
    r = H / gv_h
    assert np.max(np.abs(20 * np.log10(np.abs(r)))) < 0.2
    assert np.max(np.abs(np.angle(r, deg=True))) < 2.0


def test_truth_contents(platform, clean_sweep):
    """/truth: paper-form parameters rebuild Ga; Gv_num/den equals the closed velocity loop
    evaluated block by block."""
    t = clean_sweep.truth
    g = ga_form(t["Ka"], t["wn"], t["xi"], t["Ta"])
    w = np.geomspace(1, 1e4, 50)
    # Ga rebuilt from its factored parameters: measured 7.9e-16 relative; 1e-9 allows the factoring's
    # root round-off, far below a wrong parameter (the file keeps repr digits)
    np.testing.assert_allclose(g.freqresp(w), platform.Ga.freqresp(w), rtol=1e-9)
    s = 1j * w
    L1 = platform.Ga(s) * platform.Ca(s)
    ref = (L1 * platform.Cv(s) / s) / (1 + L1 + L1 * platform.Cv(s) / s)
    gv = np.polyval(t["Gv_num"], s) / np.polyval(t["Gv_den"], s)
    # measured 4.7e-16 relative; 1e-9 is far above round-off. wn and xi against the figures the
    # reference platform is known by (41.476, 5 digits; 0.35, 2): measured 5.5e-6 and 2.7e-5 relative
    np.testing.assert_allclose(gv, ref, rtol=1e-9)
    assert t["wn"] == pytest.approx(41.476, rel=1e-4) and t["xi"] == pytest.approx(0.35, rel=1e-3)
    with pytest.raises(ValueError):     # the velocity object is not of Ga's form: no parameters for it
        factor_ga(velocity_object(platform.Ga, platform.Ca, platform.Cv), strict=True)
    for key in ("seed", "Ga_num", "Ga_den", "hold_delay_s", "accel_noise_density", "gyro_arw", "ccd_noise_rms"):
        assert key in t


def _small(platform, seed, excitation="stepped-sine"):
    return sweep_experiments(platform, seed=seed, excitation=excitation, accel_range_hz=(20, 200),
                             velocity_range_hz=(20, 60), accel_steps=3, velocity_steps=2, duration_s=1.0)


def test_same_seed_identical_datasets(platform, tmp_path):
    paths = []
    for i, seed in enumerate((3, 3, 4)):
        p = tmp_path / f"s{i}.h5"
        write_sweep(p, _small(platform, seed))
        paths.append(p)

    def blobs(p):
        with h5py.File(p, "r") as f:
            return {f"{g}/{k}": f[g][k][()].tobytes() for g in ("acceleration", "velocity") for k in f[g]}
    a, b, c = (blobs(p) for p in paths)
    assert a == b
    assert a["acceleration/output"] != c["acceleration/output"]
    assert a["acceleration/input"] == c["acceleration/input"]


@pytest.mark.parametrize("excitation", ["chirp", "multisine"])
def test_other_excitations_readable(platform, tmp_path, excitation):
    p = tmp_path / "x.h5"
    write_sweep(p, _small(platform, 0, excitation))
    sw = read_sweep(p)
    e = sw.experiments["acceleration"]
    assert e.excitation == excitation and e.input.size == 5000 * (1 if excitation == "chirp" else 4)
    assert np.all(np.isfinite(e.output)) and np.std(e.output) > 0


@pytest.mark.parametrize("args,needle", [
    (["--excitation", "noise"], "--excitation"),
    (["--accel-range", "1-2600"], "Nyquist"),
    (["--velocity-range", "1-abc"], "--velocity-range"),
    (["--accel-amplitude", "0"], "amplitude"),
    (["--excitation", "chirp", "--duration", "-2"], "duration"),
])
def test_sweep_bad_input(tmp_path, capsys, args, needle):
    out = tmp_path / "s.h5"
    with pytest.raises(SystemExit) as ei:
        main(["simulate", "sweep", "-o", str(out), "--quiet", *args])
    assert ei.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_sweep_unwritable_output(tmp_path, capsys):
    with pytest.raises(SystemExit) as ei:
        main(["simulate", "sweep", "-o", str(tmp_path / "nope" / "s.h5"), "--quiet"])
    assert ei.value.code == 2 and "not writable" in capsys.readouterr().err


def test_sweep_cli_writes_valid_file_no_progress_without_tty(tmp_path):
    """Real subprocess with stderr a pipe: a readable file, no progress bar on stderr."""
    out = tmp_path / "sweep.h5"
    r = subprocess.run([sys.executable, "-m", "dualdob", "simulate", "sweep", "-o", str(out), "--seed", "2",
                        "--accel-range", "10-100", "--velocity-range", "10-50"],
                       capture_output=True, text=True, cwd=tmp_path, env={**os.environ})
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert "wrote" in r.stdout
    sw = read_sweep(out)
    assert set(sw.experiments) == {"acceleration", "velocity"} and sw.truth["seed"] == 2
    assert [p.name for p in Path(tmp_path).iterdir()] == ["sweep.h5"]
