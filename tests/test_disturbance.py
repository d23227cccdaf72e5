"""The random-phase multisine's inverse-FFT evaluation against the direct sum of its lines."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dualdob.psdfile import example_psd_path, read_psd
from dualdob.sim.disturbance import RandomPhaseMultisine


def _bound(ms: RandomPhaseMultisine, t: np.ndarray, power: int) -> float:
    # Error bound of the two evaluations, not a measured value: the direct sum's phase w_k t
    # carries a rounding of eps (w_k t_max + 2 pi), the FFT's sum one of eps log2(P) per line;
    # 64 covers the constants of both (sin/cos rounding, the accumulation over blocks).
    eps = np.finfo(float).eps
    wk = 2 * np.pi * ms.freq_hz
    per_line = eps * (wk * np.abs(t).max() + 2 * np.pi + np.log2(t.size))
    return 64 * float(np.sum(ms.amplitude_rad * wk ** power * per_line))


def test_fft_evaluation_equals_the_direct_sum():
    psd = read_psd(example_psd_path())
    fs, period = 5000.0, 2.0
    ms = RandomPhaseMultisine.from_psd(psd, period, 3)
    direct = replace(ms, period_s=None)
    for t in (np.arange(int(2.5 * period * fs)) / fs,            # more than a period: repeats
              0.123 + np.arange(int(period * fs)) / fs):          # a grid that does not start at 0
        assert ms._bins(t) is not None
        for m, (x, y) in enumerate(zip(ms.signals(t), direct.signals(t))):
            assert np.max(np.abs(x - y)) <= _bound(ms, t, m), m


def test_grids_off_the_period_use_the_direct_sum():
    psd = read_psd(example_psd_path())
    ms = RandomPhaseMultisine.from_psd(psd, 2.0, 3)
    assert ms._bins(np.arange(1000) / 4999.3) is None               # 2 s is no whole number of samples
    assert ms._bins(np.sort(np.random.default_rng(0).uniform(0, 1, 100))) is None   # not uniform
    assert ms._bins(np.arange(100) / 20.0) is None                  # lines above P/2 (20 Hz at 20 Hz)
