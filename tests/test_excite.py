"""Excitation design: lines, phases, crest factor, shaping, files (each against a second way)."""

from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest
import scipy.fft
import scipy.io
import scipy.signal

from dualdob.errors import SpecificationError
from dualdob.excite import crest
from dualdob.excite.design import design_multisine, shaped_amplitudes, stepped_sine
from dualdob.excite.lines import line_grid
from dualdob.excite.noise import line_variance
from dualdob.excite.writers import (
    c_header,
    csv_decimals,
    fixed_decimal_text,
    int16_codes,
    skeleton,
    write_csv,
    write_mat,
)
from dualdob.sweepfile import read_sweep, write_sweep

GCC = shutil.which("gcc")


def excited(x: np.ndarray) -> np.ndarray:
    """Bins with power in one period, by numpy's FFT (the lines as a player would see them)."""
    X = np.abs(np.fft.rfft(x))
    # the FFT leaves round-off of eps sqrt(N) in an empty bin (measured 5.2e-16 of the peak) and
    # the designs' lines are flat (at least 1 - 1e-15 of it): 1e-9 is far from both
    return np.flatnonzero(X > 1e-9 * X.max())


def test_lines_are_the_bins_the_signal_excites() -> None:
    for fam, rule in (("full", "lin"), ("full", "log:30"), ("odd", "lin"), ("odd-odd", "lin")):
        g = line_grid((3.0, 400.0), 2000.0, period_s=0.5, lines=rule, family=fam)
        e = design_multisine(g, 1.0, kind={"full": "multisine"}.get(fam, fam), optimise=False)
        assert np.array_equal(excited(e.x), g.bins)
    oo = line_grid((13.0, 249.0), 2500.0, df_hz=1.0, family="odd-odd")
    # the FdiTools odd-odd design of the real two-mass record: 60 lines 13, 17, ..., 249 Hz
    assert oo.bins.size == 60 and np.all(oo.bins % 4 == 1) and oo.bins[0] == 13 and oo.bins[-1] == 249


def test_log_lines_merge_on_the_grid_as_the_issue_counts() -> None:
    g = line_grid((1.0, 1000.0), 5000.0, period_s=10.0, lines="log:200")
    assert g.bins.size == 188 and g.period_samples == 50000


@pytest.mark.parametrize("kw, words", [
    (dict(band_hz=(10.0, 2600.0), fs_hz=5000.0, period_s=1.0), "Nyquist"),
    (dict(band_hz=(1.0, 10.0), fs_hz=100.0, period_s=1.0, lines="log:20"), "holds only 10"),
    (dict(band_hz=(0.5, 10.0), fs_hz=100.0, period_s=1.0), "does not hold the lowest line"),
    (dict(band_hz=(1.0, 10.0), fs_hz=100.0, period_s=1.0005), "whole number"),
])
def test_bad_grids_say_what_and_how(kw: dict, words: str) -> None:
    with pytest.raises(SpecificationError, match=words):
        line_grid(**kw)


def test_synthesis_is_the_sum_of_cosines() -> None:
    rng = np.random.default_rng(3)
    k = np.array([1, 4, 7, 30])
    A, ph = rng.uniform(0.1, 1, 4), rng.uniform(0, 2 * np.pi, 4)
    n = np.arange(64)
    direct = sum(a * np.cos(2 * np.pi * kk * n / 64 + p) for a, kk, p in zip(A, k, ph))
    # the arguments reach 185 rad, so each cosine carries eps * 185 = 4e-14 (measured 1.9e-14 at
    # most); np.allclose's default rtol 1e-5 (with atol 1e-13) is far above that
    assert np.allclose(crest.synthesize(64, k, A, ph), direct, atol=1e-13)


def test_lp_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(1)
    k = np.arange(2, 40, 3)
    A = rng.uniform(0.5, 1.0, k.size)
    for p in (4, 64):
        f = crest._lp_objective(512, k, A, p)
        x0 = rng.uniform(0, 2 * np.pi, k.size)
        g = f(x0)[1]
        h = 1e-3
        fd = np.array([(f(x0 + h * d)[0] - f(x0 - h * d)[0]) / (2 * h) for d in np.eye(k.size)])
        # central differences: truncation ~h^2 = 1e-6, plus the single-precision FFTs' ~1e-7 rounding
        # of the objective over 2h, ~1e-4 of the gradient (measured 1.5e-4); 2e-3 leaves 10x
        assert np.allclose(g, fd, atol=2e-3 * np.abs(g).max()), p


def _lp_with_temporaries(n: int, k: np.ndarray, A: np.ndarray, p: int, phi: np.ndarray) -> tuple[float, np.ndarray]:
    """The L_p objective and gradient of crest's module docstring, one temporary per step."""
    X = np.zeros(n // 2 + 1, np.complex64)
    e = np.exp(1j * phi)
    X[k] = A * (n / 2) * e
    x = scipy.fft.irfft(X, n)
    m = float(np.max(np.abs(x)))
    z = x / np.float32(m)
    zp = z ** 2
    for _ in range(int(math.log2(p)) - 1):
        zp = zp * zp
    S = float(zp.sum(dtype=np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(z != 0, zp / z, np.float32(0.0))
    G = scipy.fft.rfft(g)[k].astype(complex)
    return math.log(m) + math.log(S) / p, -A * np.imag(e * np.conj(G)) / (m * S)


def test_lp_objective_is_the_formula_with_temporaries() -> None:
    # the objective works in buffers it keeps; every value goes through the same float operations
    # as the formula with a fresh array per step, so the two agree to the last bit (no tolerance:
    # any difference would change the L-BFGS path, hence the designed signal)
    rng = np.random.default_rng(5)
    k = np.unique(np.geomspace(1, 1500, 120).astype(int))
    A = rng.uniform(0.3, 1.0, k.size)
    for p in crest.LP_SCHEDULE:
        f = crest._lp_objective(4096, k, A, p)
        for _ in range(3):          # the buffers are reused from one evaluation to the next
            phi = rng.uniform(0, 2 * np.pi, k.size)
            v, g = f(phi)
            v0, g0 = _lp_with_temporaries(4096, k, A, p, phi)
            assert v == v0 and np.array_equal(g, g0), p


#: Every 125th sample of the 200-line (5-1000 Hz, 0.2 s) design and every 4096th of the 2^16-sample
#: (1-1000 Hz log:200, 13.1072 s) one, at 5 kHz and peak 1, as the objective with temporaries
#: designed them (scipy 1.17 pocketfft and L-BFGS-B: another scipy may take another path).
_DESIGNED = {
    (5.0, 0.2, "lin"): (1.343, [-0.2108354369093109, -0.9948656957397888, 0.7695119951354326, 0.4189405254196025,
                                0.972428960244416, 0.2877147654138402, -0.8213207984959957, 0.7911208172425355]),
    (1.0, 13.1072, "log:200"): (2.369, [
        -0.554988204307318, -0.3744192731698565, 0.49709910976307087, 0.03261384789874082, -0.302105669697865,
        -0.19802227492835206, 0.30340091085350107, -0.4596249126779556, -0.08490444646422037, 0.2758984721101254,
        -0.3637133341903139, 0.054626050864901014, 0.1580696314199437, 0.7278823701608521, 0.5499905507043059,
        0.6531815722004384]),
}


@pytest.mark.parametrize("lo, period, rule", list(_DESIGNED))
def test_fixed_designs_keep_their_signal(lo: float, period: float, rule: str) -> None:
    cf, samples = _DESIGNED[(lo, period, rule)]
    e = design_multisine(line_grid((lo, 1000.0), 5000.0, period_s=period, lines=rule), 1.0)
    step = e.x.size // len(samples)
    # measured: bit for bit the stored samples; 1e-12 of the peak is the bound the design must
    # keep (a different optimiser path moves samples by 1e-4 or more, a crest factor's 3rd digit)
    assert np.allclose(e.x[::step], samples, rtol=0, atol=1e-12)
    assert round(e.crest, 3) == cf


def test_schroeder_published_crest_and_the_issues_target() -> None:
    # 200 lines every 5 Hz from 5 to 1000 Hz at 5 kHz: Schroeder phases give 1.69 (issue), the
    # optimisation must reach <= 1.40
    g = line_grid((5.0, 1000.0), 5000.0, period_s=0.2)
    A = np.ones(g.bins.size)
    c_s = crest.crest_factor(crest.synthesize(g.period_samples, g.bins, A, crest.schroeder_phases(A)))
    assert round(c_s, 2) == 1.69
    e = design_multisine(g, 2.0, seed=0)
    # 1.40 is the requirement, not a tolerance (measured 1.343, the same for seeds 0-3); the peak
    # is scaled to the amplitude asked for: measured exact, 1e-12 allows the scaling's rounding
    assert e.crest <= 1.40
    assert abs(np.max(np.abs(e.x)) - 2.0) < 1e-12
    # the amplitudes are untouched by the phase optimisation: flat, from the FFT of the period
    X = np.abs(np.fft.rfft(e.x))[g.bins] * 2 / g.period_samples
    # the FFT of 1000 samples against the design: measured 6.7e-16 relative, and equal amplitudes
    # (ptp 0); 1e-10 and 1e-12 allow the FFT's eps log2(N) rounding with room
    assert np.allclose(X, e.amplitudes, rtol=1e-10) and np.ptp(e.amplitudes) < 1e-12


def test_shaped_lines_give_equal_output_lines() -> None:
    # oracle: the output spectrum of the shaped multisine through G (scipy.signal.freqs), flat
    num, den = [3.439, 0, 0], [0.00035, 1.01, 29.63, 1720]
    g = line_grid((2.0, 300.0), 5000.0, period_s=1.0, lines="log:40")
    _, G = scipy.signal.freqs(num, den, 2 * np.pi * g.freq_hz)
    e = design_multisine(g, 1.0, relative_amplitudes=shaped_amplitudes(G), optimise=False)
    out = np.abs(G) * np.abs(np.fft.rfft(e.x))[g.bins]
    # flat up to the FFT's and freqs' rounding: measured 1.5e-15; 1e-9 is far above it and far
    # below a line left unshaped (|G| spans two decades here)
    assert np.ptp(out) / out.mean() < 1e-9


def test_stepped_sine_is_the_simulators() -> None:
    from dualdob.sim.experiments import stepped_sine as sim_steps

    e = stepped_sine(1.0, 1000.0, 30, 1.0, 5000.0, settle_s=0.5)
    s = sim_steps(1.0, 1000.0, 30, 1.0, 5000.0, settle_s=0.5)
    assert np.array_equal(e.x, s.x) and np.array_equal(e.steps.start, s.step_start)


def test_line_variance_matches_a_monte_carlo_of_the_periodic_estimator() -> None:
    from dualdob.sweepfile import Experiment
    from dualdob.sysid.frf import estimate_frf

    fs, P, M, sigma = 1000.0, 4, 200, 0.05
    g = line_grid((5.0, 200.0), fs, period_s=0.2, lines="lin")
    e = design_multisine(g, 1.0, periods=P)
    b, a = scipy.signal.butter(2, 0.1)
    x = np.tile(e.x, P + 1)                        # one period to settle, dropped
    y0 = scipy.signal.lfilter(b, a, x)[e.x.size:]
    rng = np.random.default_rng(7)
    H = np.array([estimate_frf(Experiment("acceleration", fs, "multisine", e.signal, y0 + sigma * rng.normal(size=y0.size)),
                               period_samples=g.period_samples).H for _ in range(M)])
    _, v = line_variance(e, lambda f: np.full(np.shape(f), 2 * sigma**2 / fs))   # white: S = 2 sigma^2 / fs
    ratio = np.var(H, axis=0) / v                                                 # E|H - EH|^2 per line
    # each line's MC variance has relative sd 1/sqrt(M) = 7 %; the mean over 40 lines 1.1 %: 5 % is > 4 sd
    assert abs(ratio.mean() - 1) < 0.05
    assert np.all(np.abs(ratio - 1) < 6 / math.sqrt(M))


def test_files_read_back(tmp_path) -> None:  # noqa: ANN001
    g = line_grid((5.0, 400.0), 2000.0, period_s=0.5, family="odd-odd")
    e = design_multisine(g, 3.0, kind="odd-odd", periods=3, seed=4)
    write_csv(tmp_path / "e.csv", e, "V")
    t, x = np.loadtxt(tmp_path / "e.csv", delimiter=",", skiprows=1, unpack=True)
    # the stated resolution: csv_decimals(3 V) = 9 decimals, each value correctly rounded, so within
    # half the last decimal (plus the parse's half ulp, < 1e-15 at 3 V)
    d = csv_decimals(e.peak)
    assert d == 9 and np.max(np.abs(x - e.signal)) <= 0.5 * 10.0 ** -d + 1e-15
    assert np.array_equal(np.round(t * 2000.0), np.arange(e.signal.size))
    write_mat(tmp_path / "e.mat", e, "V")
    m = scipy.io.loadmat(tmp_path / "e.mat", squeeze_me=True)
    assert np.array_equal(m["x"], e.x) and np.array_equal(m["excited_bins"].astype(int), g.bins) and m["fs"] == 2000.0
    write_sweep(tmp_path / "e.h5", skeleton(e, "acceleration"))
    ex = read_sweep(tmp_path / "e.h5").experiments["acceleration"]
    assert ex.output is None and ex.period_samples == g.period_samples and np.array_equal(ex.excited_bins, g.bins)
    assert np.array_equal(ex.input, e.signal)


@pytest.mark.parametrize("decimals", [0, 1, 2, 5, 9, 11])
def test_fixed_decimal_text_is_pythons_correctly_rounded_format(decimals: int) -> None:
    # oracle: Python's "%.<d>f" (correctly rounded, half to even on exact ties); exact equality
    rng = np.random.default_rng(decimals)
    q = 10.0 ** -decimals
    v = np.concatenate([rng.normal(size=4000) * 30 * q * 10 ** min(decimals, 9),
                        (rng.integers(-4000, 4000, 2000) + 0.5) * q,          # exact or near ties
                        rng.uniform(-1, 1, 500) * q * 1e3 + 0.5 * q,
                        [0.0, -0.0, -1e-300, 1e-300, 0.5, 1.5, 2.5, -2.5, 9999.0, 10000.0, 99999.5 * q],
                        np.arange(3000) / 3000.0])
    v = v[np.abs(v) * 10.0 ** decimals < 1e10]             # the CSV's range: |x| 10^d < 10^10
    codes, mask = fixed_decimal_text(v, decimals)
    got = [bytes(c[m]).decode() for c, m in zip(codes, mask)]
    assert got == [f"%.{decimals}f" % x for x in v]


def test_csv_rows_are_the_percent_template(tmp_path) -> None:  # noqa: ANN001
    g = line_grid((5.0, 400.0), 2000.0, period_s=0.5)
    e = design_multisine(g, 0.7, periods=3)
    write_csv(tmp_path / "e.csv", e, "rad/s")
    d = csv_decimals(e.peak)
    rows = "".join(f"%.9f,%.{d}f\n" % (i / e.fs_hz, x) for i, x in enumerate(e.signal.tolist()))
    assert (tmp_path / "e.csv").read_text() == "t_s,x_rad_s\n" + rows


@pytest.mark.skipif(GCC is None, reason="gcc not installed")
@pytest.mark.parametrize("peak", [2.5, 1.0])      # 1.0: the peak sample is a whole number, still a C float literal
def test_c_header_compiles_and_holds_the_samples(tmp_path, peak: float) -> None:  # noqa: ANN001
    g = line_grid((5.0, 200.0), 1000.0, period_s=0.25)
    e = design_multisine(g, peak, periods=2)
    (tmp_path / "exc.h").write_text(c_header(e, "V", name="exc"))
    (tmp_path / "main.c").write_text('#include <stdio.h>\n#include "exc.h"\nint main(void){unsigned i;'
                                     'printf("%u %.9g %u %.9g\\n", EXC_LENGTH, (double)EXC_FS_HZ, EXC_PERIODS, (double)EXC_PEAK);'
                                     'for(i=0;i<EXC_LENGTH;i++) printf("%.9g %d\\n", (double)EXC_F32[i], EXC_I16[i]);'
                                     'return 0;}\n')
    subprocess.run([GCC, "-std=c99", "-Wall", "-Werror", "-o", str(tmp_path / "m"), str(tmp_path / "main.c")], check=True)
    out = subprocess.run([str(tmp_path / "m")], check=True, capture_output=True, text=True).stdout.split("\n")
    n, fs, per, peak_c = out[0].split()
    assert (int(n), float(fs), int(per), float(peak_c)) == (e.x.size, 1000.0, 2, peak)
    vals = np.array([list(map(float, r.split())) for r in out[1:] if r])
    assert np.array_equal(vals[:, 0].astype(np.float32), e.x.astype(np.float32))   # %.9g round-trips a float
    assert np.array_equal(vals[:, 1], int16_codes(e.x, e.peak)) and np.abs(vals[:, 1]).max() == 32767
