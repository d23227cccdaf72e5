"""The frequency lines of a periodic excitation: which DFT bins of one period it excites.

A period of ``N`` samples at ``fs`` puts the DFT lines on the grid ``k df`` with ``df = fs / N``.
An excitation excites a set of bins ``k`` (``1 <= k < N/2``); the other bins of its band stay empty
and measure the noise (and, for the odd families, the nonlinear distortion):

* ``full``: every bin of the band (``lin``) or log-spaced bins (``log:N``, rounded to the grid,
  duplicates merged);
* ``odd``: odd bins only, so even-order nonlinear distortion falls on the empty even bins;
* ``odd-odd``: bins ``k = 4 m + 1`` only. Even-order products of such lines land on even bins, odd-order
  products on bins ``4 m + 1`` and ``4 m + 3``, so the empty odd bins (``4 m + 3``) see the odd
  distortion and the empty even bins the even distortion (Pintelon and Schoukens,
  *System Identification: A Frequency Domain Approach*, 2nd ed., ch. 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dualdob.errors import SpecificationError

__all__ = ["FAMILIES", "DEFAULT_LINES", "LineGrid", "line_grid", "period_samples"]

FAMILIES = ("full", "odd", "odd-odd")
#: The line rule of a multisine when none is given: about 13 lines per decade over 1-1000 Hz,
#: near the default stepped sine's 10 steps per decade. Many more lines cost precision for the same
#: peak and time: the peak's power is shared by every line, and on a grid coarser than the log
#: spacing the low decades (where the resonance sits) keep only their few bins while the upper
#: decades take the rest (log:200 on a 0.5 Hz grid: 19 of 150 lines below 10 Hz; docs/experiment.md,
#: bench/bench_excite.py section 3).
DEFAULT_LINES = "log:40"


@dataclass(frozen=True)
class LineGrid:
    """The excited DFT bins of one period.

    Attributes
    ----------
    fs_hz : float
        Sample rate [Hz].
    period_samples : int
        Samples in one period ``N``.
    bins : ndarray of int
        Excited bins ``k`` (``f = k fs / N``), increasing.
    family : {"full", "odd", "odd-odd"}
    band_hz : (float, float)
        The band the lines were chosen in [Hz].

    Examples
    --------
    >>> g = line_grid((5.0, 20.0), 100.0, period_s=0.2)
    >>> g.df_hz, g.bins.tolist()
    (5.0, [1, 2, 3, 4])
    """

    fs_hz: float
    period_samples: int
    bins: np.ndarray
    family: str
    band_hz: tuple[float, float]

    @property
    def df_hz(self) -> float:
        """Line spacing ``fs / N`` [Hz]."""
        return self.fs_hz / self.period_samples

    @property
    def freq_hz(self) -> np.ndarray:
        """Frequencies of the excited lines [Hz]."""
        return self.bins * self.df_hz

    @property
    def period_s(self) -> float:
        """Length of one period [s]."""
        return self.period_samples / self.fs_hz


def period_samples(fs_hz: float, *, period_s: float | None = None, df_hz: float | None = None) -> int:
    """Samples in one period from ``period_s`` [s] or the line spacing ``df_hz`` [Hz].

    Raises
    ------
    SpecificationError
        Neither or both given, or a period that is not a whole number of samples.

    Examples
    --------
    >>> period_samples(5000.0, period_s=0.2)
    1000
    """
    if not (math.isfinite(fs_hz) and fs_hz > 0):
        raise SpecificationError.on("fs_hz", f"{fs_hz!r} Hz must be a positive sample rate")
    if (period_s is None) == (df_hz is None):
        raise SpecificationError.on(None, "give the period ({period_s} SECONDS) or the line spacing ({df_hz} HZ), one of them")
    what, t = ("period_s", period_s) if period_s is not None else ("df_hz", 1.0 / df_hz if df_hz else math.inf)
    if not (math.isfinite(t) and t > 0):
        raise SpecificationError.on(what, "must be positive and finite")
    n = t * fs_hz
    N = int(round(n))
    if N < 4 or abs(n - N) > 1e-6 * max(1.0, n):
        raise SpecificationError(f"{what}: one period is {n:.6g} samples at {fs_hz:g} Hz; it must be a whole number "
                                 f"of at least 4 samples: choose a period that is a multiple of 1/fs = {1 / fs_hz:g} s")
    return N


def line_grid(band_hz: tuple[float, float], fs_hz: float, *, period_s: float | None = None,
              df_hz: float | None = None, lines: str = "lin", family: str = "full") -> LineGrid:
    """Choose the excited bins of a band.

    Parameters
    ----------
    band_hz : (float, float)
        Lowest and highest line [Hz].
    fs_hz : float
        Sample rate [Hz].
    period_s, df_hz : float
        Period [s] or line spacing [Hz] (one of them).
    lines : str
        ``"lin"`` (every bin of the family in the band) or ``"log:N"`` (``N`` log-spaced lines
        rounded to the family's bins; lines that round to the same bin are merged).
    family : {"full", "odd", "odd-odd"}

    Raises
    ------
    SpecificationError
        A band at or above Nyquist, a period too short for the lowest line, more lines asked
        than the band has bins, an unknown family or line rule.

    Examples
    --------
    >>> line_grid((1.0, 10.0), 100.0, period_s=1.0, family="odd-odd").bins.tolist()
    [1, 5, 9]
    """
    if family not in FAMILIES:
        raise SpecificationError(f"line family {family!r} is unknown; use one of {', '.join(FAMILIES)}")
    N = period_samples(fs_hz, period_s=period_s, df_hz=df_hz)
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise SpecificationError.on("band_hz", f"{lo:g}-{hi:g} Hz must be an increasing pair of positive frequencies")
    if hi >= fs_hz / 2:
        raise SpecificationError.on("band_hz", f"{lo:g}-{hi:g} Hz reaches the Nyquist frequency {fs_hz / 2:g} Hz "
                                    f"of {{fs_hz}} {fs_hz:g} Hz; lower the band's top or raise {{fs_hz}}")
    df = fs_hz / N
    if lo < df * (1 - 1e-9):
        raise SpecificationError.on("period_s", f"one period of {N / fs_hz:g} s (df = {df:g} Hz) does not hold the lowest "
                                    f"line {lo:g} Hz; lengthen the period to at least {1 / lo:g} s or raise the band's bottom")
    k = np.arange(math.ceil(lo / df - 1e-9), math.floor(hi / df + 1e-9) + 1, dtype=np.int64)
    if family == "odd":
        k = k[k % 2 == 1]
    elif family == "odd-odd":
        k = k[k % 4 == 1]
    if k.size == 0:
        raise SpecificationError.on("band_hz", f"{lo:g}-{hi:g} Hz holds no {family} bin at df = {df:g} Hz; widen the band "
                                    "or lengthen the period")
    rule = str(lines).strip().lower()
    if rule == "lin":
        bins = k
    elif rule.startswith("log:"):
        try:
            n = int(rule[4:])
        except ValueError:
            raise SpecificationError.on("lines", f"{lines!r} is not lin or log:N (N a whole number)") from None
        if n < 1:
            raise SpecificationError.on("lines", f"{lines!r} asks for no line; use log:N with N >= 1")
        if n > k.size:
            raise SpecificationError.on("lines", f"{lines!r} asks for {n} lines but {lo:g}-{hi:g} Hz holds only {k.size} "
                                        f"{family} bins at df = {df:g} Hz; ask for at most {k.size}, use lin, or lengthen "
                                        "the period")
        targets = np.geomspace(k[0], k[-1], n) if n > 1 else np.array([float(k[0])])
        # nearest bin of the family for each log-spaced target
        pos = np.clip(np.searchsorted(k, targets), 1, k.size - 1) if k.size > 1 else np.zeros(n, int)
        if k.size > 1:
            left = k[pos - 1]
            right = k[pos]
            pick = np.where(np.abs(targets - left) <= np.abs(right - targets), left, right)
        else:
            pick = k[pos]
        bins = np.unique(pick)
    else:
        raise SpecificationError.on("lines", f"{lines!r} is not lin or log:N")
    return LineGrid(float(fs_hz), N, bins.astype(np.int64), family, (lo, hi))
