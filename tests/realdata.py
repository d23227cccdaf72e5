"""Where the shared third-party data sets are: ``$DUALDOB_REAL_DATA``, or a ``shared/data/real``
folder beside one of this checkout's parent folders (no machine path is written in the repository)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.io

__all__ = ["real_data_dir", "motor_bench_frf"]


def real_data_dir() -> Path:
    """The data folder (it may not exist: tests then skip with the path they looked for)."""
    env = os.environ.get("DUALDOB_REAL_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "shared" / "data" / "real"
        if cand.is_dir():
            return cand
    return here.parents[1] / "shared" / "data" / "real"


def motor_bench_frf(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motor side's acceleration FRF of an FdiTools two-mass record (``MultisineTypeA/B.mat``).

    A nonparametric estimate independent of dualdob's estimators: the period-averaged DFT
    (2500-sample periods at 2500 Hz, 1 Hz lines; the first period dropped as a transient) at
    the lines the one-period excitation ``ref`` excites, ``H = mean Y / mean U`` of the q-axis
    current ``iq_adx`` [A] to the motor angle ``theta_mx`` [rad], the variance of the mean from
    the per-period spread. The bench measures an angle: the acceleration FRF is the angle FRF
    times ``(j w)^2`` (variance times ``w^4``), as identify forms it from the MAT file with
    ``--output-quantity angle``. Returns ``(freq_hz, H [rad/s^2/A], variance)``.
    """
    d = scipy.io.loadmat(path, squeeze_me=True)
    u, y = np.asarray(d["iq_adx"], float), np.asarray(d["theta_mx"], float)
    N = 2500
    P = u.size // N
    U = np.fft.rfft(u[N:P * N].reshape(P - 1, N), axis=1)
    Y = np.fft.rfft(y[N:P * N].reshape(P - 1, N), axis=1)
    R = np.abs(np.fft.rfft(np.asarray(d["ref"], float)))
    lines = np.flatnonzero(R > 1e-3 * R.max())
    lines = lines[lines > 0]
    Hp = Y[:, lines] / U[:, lines]
    H = Y[:, lines].mean(0) / U[:, lines].mean(0)
    v = np.var(Hp, axis=0, ddof=1) / Hp.shape[0]
    w = 2 * np.pi * lines
    return lines.astype(float), H * (1j * w) ** 2, v * w**4
