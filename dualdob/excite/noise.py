"""How precisely a design measures the FRF: the variance of each line under a given output noise.

Output noise of one-sided PSD ``S(f)`` [output unit^2/Hz] sampled at ``fs`` has, in the DFT of
``N`` samples (unnormalised), ``E|N_k|^2 = N fs S(f_k) / 2`` (white noise: ``N sigma^2`` with
``sigma^2 = S fs / 2``). A line ``A cos(2 pi f t + phi)`` of the input has ``|U_k| = N A / 2``, so
the estimate ``Y_k / U_k`` from ``N`` samples has ``var H_k = 2 S(f_k) fs / (N A^2)``: for a
multisine ``N`` is the ``P`` periods measured (``P N_period``), for a stepped sine the analysis
window of the step. This is the variance the periodic and the stepped-sine estimators of
:mod:`dualdob.sysid.frf` estimate from the spread of the periods (the input taken noise-free).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .design import Excitation

__all__ = ["line_variance"]


def line_variance(e: Excitation, psd: Callable[[np.ndarray], np.ndarray], *,
                  periods: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Lines [Hz] and the variance of the FRF estimate at each (``E|H - E H|^2``).

    Parameters
    ----------
    e : Excitation
        A multisine (lines and amplitudes) or a stepped sine (steps and peak amplitude); a chirp
        has no lines and raises ``ValueError``.
    psd : callable
        ``S(f)`` [output unit^2/Hz], one-sided, of the output noise.
    periods : int, optional
        Periods measured (multisine); default ``e.periods``.

    Examples
    --------
    >>> from dualdob.excite.lines import line_grid
    >>> from dualdob.excite.design import design_multisine
    >>> e = design_multisine(line_grid((10.0, 40.0), 1000.0, period_s=0.1), 1.0, optimise=False, periods=4)
    >>> f, v = line_variance(e, lambda f: np.full(np.shape(f), 2e-3))
    >>> np.allclose(v, 2 * 2e-3 * 1000.0 / (4 * 100 * e.amplitudes ** 2))
    True
    """
    fs = e.fs_hz
    if e.grid is not None:
        P = e.periods if periods is None else int(periods)
        f = e.grid.freq_hz
        n = P * e.grid.period_samples
        return f, 2 * np.asarray(psd(f), float) * fs / (n * e.amplitudes ** 2)
    if e.steps is not None:
        f = e.steps.freq_hz
        n = (e.steps.stop - e.steps.start).astype(float)
        return f, 2 * np.asarray(psd(f), float) * fs / (n * e.peak ** 2)
    raise ValueError(f"a {e.kind} has no lines to predict the variance of")
