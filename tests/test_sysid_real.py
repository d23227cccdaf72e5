"""Real data: the DaISy flexible robot arm (torque -> arm acceleration) through the CSV path.

DaISy, Database for the Identification of Systems (B. De Moor, ed., KU Leuven), "flexible
robot arm" (W. Favoreel; data from H. Van Brussel and J. Swevers). The record is read from
the shared data folder (``tests/realdata.py``: ``$DUALDOB_REAL_DATA`` or ``shared/data/real``
beside a parent of the checkout; not copied into the repository: the data carry no licence text
beyond "cite DaISy"). The sample rate is not given; we assume fs = 100 Hz (the 0.01 s other
toolkits use), so frequencies below scale with the true fs; normalised frequencies
(f / fs) do not depend on it.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from dualdob.errors import collect_warnings
from dualdob.sysid import estimate_frf, fit_ga, read_csv_timeseries

from .realdata import real_data_dir

DAT = real_data_dir() / "daisy_robot_arm" / "robot_arm.dat"
SHA256 = "4ee167a8a28ce0da868d1b42f6a2fe0c456ea0e56b60c70915bf6d4a2a933635"
FS = 100.0        # assumption (module docstring)

pytestmark = pytest.mark.skipif(not DAT.is_file(), reason=f"DaISy robot-arm record not present at {DAT}")


def test_robot_arm_first_resonance():
    assert hashlib.sha256(DAT.read_bytes()).hexdigest() == SHA256
    e = read_csv_timeseries(DAT, FS, 0, 1, "acceleration", excitation="multisine")   # whitespace separated
    assert e.input.size == 1024
    # periodic excitation: the second half is close to minus the first (odd harmonics of 1024 samples)
    u = e.input
    # the record is fixed (its hash above): measured 0.12 of the peak, the rig's noise; an input
    # without that symmetry differs by O(1) of the peak
    assert np.max(np.abs(u[512:] + u[:512])) < 0.2 * np.max(np.abs(u))
    E = estimate_frf(e, period_samples=1024)
    assert "odd harmonics" in E.notes[0]
    band = (0.05 * FS, 0.07 * FS)                      # around the first resonance near 0.060 fs
    with collect_warnings():            # the fit's refusals of Ta and xi are its notes, checked below
        m = fit_ga(E, band_hz=band)
    wn_hz = m.params["wn"].value / (2 * np.pi)
    inb = (E.freq_hz >= band[0]) & (E.freq_hz <= band[1])
    f_peak = E.freq_hz[inb][np.argmax(np.abs(E.H[inb]))]
    spacing = 2 * FS / 1024                            # excited (odd) lines are 2 bins apart
    assert abs(wn_hz - f_peak) < spacing, (wn_hz, f_peak)
    # measured 0.0586 fs; the window, +-0.005 fs about the resonance's 0.060 fs, is half the band fitted
    assert 0.055 < wn_hz / FS < 0.065
    # the phase turns through 180 deg between the two lines that bracket wn
    i = np.searchsorted(E.freq_hz, wn_hz)
    dphi = np.degrees(np.angle(E.H[i] / E.H[i - 1]))
    # measured 154.5 deg (25 from 180: the damping spreads the turn beyond two lines); 60 deg still
    # refuses a line pair that does not bracket the resonance (a few degrees)
    assert abs(abs(dphi) - 180) < 60
    # what the data cannot resolve is said, not hidden: the peak is narrower than the line spacing
    assert m.params["Ta"].ci95 is None and m.params["Ta"].note
    lo, hi = m.params["wn"].ci95
    assert lo < m.params["wn"].value < hi
