"""The record of a nonparametric FRF estimate and what the estimators share: the variance factor
of half-overlapped Hann segments, the Welch segment length and the log thinning of lines.

:mod:`dualdob.sysid.frf` (open loop), :mod:`dualdob.sysid.closedloop` (indirect) and
:mod:`dualdob.sysid.mimo` (per channel) all return :class:`FRFEstimate`.

Examples
--------
>>> default_nperseg(100_000)
8192
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualdob.sweepfile import FRFData

from .distortion import DistortionLines

__all__ = ["FRFEstimate", "H1_OVERLAP_FACTOR", "default_nperseg", "log_thin"]

#: ``1 + 2 rho^2`` for the correlation ``rho = 0.167`` of 50 %-overlapped Hann segments: the
#: variance of an H1 (or indirect) estimate over such segments is this much above independent ones.
H1_OVERLAP_FACTOR = 1.056


@dataclass(frozen=True)
class FRFEstimate:
    """An FRF estimate.

    Attributes
    ----------
    experiment : str
    method : str
        ``"stepped-sine"``, ``"h1"``, ``"periodic"``, ``"indirect"`` (closed loop), ``"mimo"`` (a
        channel of :mod:`dualdob.sysid.mimo`) or ``"file"`` (taken from the file's FRF group).
    freq_hz, H, variance, coherence : ndarray
        Lines kept [Hz]; response; variance of ``H`` (``E|H - E H|^2``, None if unknown);
        coherence (None for stepped sine).
    n_averages : ndarray or None
        Blocks (stepped sine) or segments (H1) averaged per line.
    excluded : tuple of dict
        ``{"freq_hz": f, "reason": text}``.
    notes : tuple of str
    distortion : DistortionLines or None
        Periodic estimates over >= 2 periods with empty bins inside the band: the levels there
        (:mod:`dualdob.sysid.distortion`).
    """

    experiment: str
    method: str
    freq_hz: np.ndarray
    H: np.ndarray
    variance: np.ndarray | None
    coherence: np.ndarray | None
    n_averages: np.ndarray | None = None
    excluded: tuple[dict[str, Any], ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)
    distortion: DistortionLines | None = None

    def to_frfdata(self) -> FRFData:
        """The kept lines as :class:`~dualdob.sweepfile.FRFData`."""
        return FRFData(self.freq_hz, self.H, self.coherence, self.variance)


def default_nperseg(n_samples: int) -> int:
    """Welch segment length [samples] for a record of ``n_samples``: the largest power of 2 <= N/8
    (at least 15 half-overlapped segments), between 16 and 65536.

    Examples
    --------
    >>> default_nperseg(100_000)
    8192
    """
    return min(1 << max(4, int(math.floor(math.log2(max(n_samples // 8, 16))))), 1 << 16)


def log_thin(freq_hz: np.ndarray, max_lines: int) -> np.ndarray:
    """Indices of at most ``max_lines`` of the increasing ``freq_hz``, nearest to log-spaced targets."""
    f = np.asarray(freq_hz, float)
    targets = np.geomspace(f[0], f[-1], max_lines)
    return np.unique(np.searchsorted(f, targets).clip(0, f.size - 1))
