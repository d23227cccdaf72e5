"""Nonlinear distortion of a periodic experiment, seen at the lines the design leaves empty.

With a random-phase multisine whose excited lines are a subset of the DFT bins, a nonlinear
system puts power on bins the input does not excite (the best-linear-approximation view,
Pintelon and Schoukens, *System Identification*, 2nd ed., ch. 3-4). Averaged over ``P`` periods,
the output DFT ``Y_j`` at an empty bin ``j`` holds the (periodic) distortion ``D_j`` plus noise:
``E |mean_p Y_p,j|^2 = |D_j|^2 + s_j^2 / P``, with ``s_j^2`` estimated per bin from the spread of
the periods, ``sum_p |Y_p,j - mean Y_j|^2 / (P (P - 1))`` for the noise of the mean. So the ratio of
the mean ``|Y|^2`` at the empty bins to the mean noise of the mean is about 1 without distortion
and ``1 + |D|^2 / (s^2/P)`` with it.

Even-order products of odd lines fall on even bins and odd-order products on odd bins: for an
odd or odd-odd design (every excited bin odd) the empty even bins measure the even distortion
and the empty odd bins the odd distortion; for other designs the empty bins see both
(``mixed``).

Distortion "dominates" the noise when its power is at least the noise's, i.e. the ratio is
>= 2 (3 dB). Averaged over ``M`` empty bins, the ratio of a distortion-free record has a standard
deviation of about ``1/sqrt(M)``, so the 3 dB threshold is more than 4 standard deviations away
for ``M >= 20``; fewer empty bins make the verdict uncertain, and the report says how many it used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["DistortionLines", "DistortionSummary", "KindLevel", "distortion_lines", "summarise_distortion",
           "distortion_warning", "DOMINATES_RATIO"]

#: Empty-bin power over noise power at which distortion counts as dominating (3 dB: D^2 >= noise).
DOMINATES_RATIO = 2.0


@dataclass(frozen=True)
class DistortionLines:
    """Per-bin levels of a periodic record (output DFT of the period mean, unnormalised).

    Attributes
    ----------
    freq_hz : ndarray
        Empty bins between the lowest and highest excited bin [Hz].
    kind : ndarray of str
        ``"odd"``, ``"even"`` or ``"mixed"`` (what the bin can hold, module docstring).
    power : ndarray
        ``|mean_p Y_p|^2`` at the empty bins.
    noise : ndarray
        Noise variance of the period mean at the empty bins.
    excited_freq_hz, excited_power, excited_noise : ndarray
        The same at the excited bins (output level and its noise).
    periods : int
    """

    freq_hz: np.ndarray
    kind: np.ndarray
    power: np.ndarray
    noise: np.ndarray
    excited_freq_hz: np.ndarray
    excited_power: np.ndarray
    excited_noise: np.ndarray
    periods: int


def distortion_lines(Y: np.ndarray, excited: np.ndarray, fs_hz: float, period: int) -> DistortionLines | None:
    """Levels at the empty and excited bins from the per-period output DFTs ``Y`` (``P x bins``).

    ``None`` with fewer than two periods (no noise estimate) or no empty bin inside the band.
    """
    P = Y.shape[0]
    k = np.asarray(excited, np.int64)
    if P < 2 or k.size == 0:
        return None
    j = np.arange(k[0], k[-1] + 1)
    j = j[~np.isin(j, k)]
    if j.size == 0:
        return None
    Ym = Y.mean(axis=0)
    noise = np.sum(np.abs(Y - Ym) ** 2, axis=0) / (P * (P - 1))
    odd_design = bool(np.all(k % 2 == 1))
    kind = np.where(j % 2 == 1, "odd", "even") if odd_design else np.full(j.size, "mixed")
    df = fs_hz / period
    return DistortionLines(j * df, kind, np.abs(Ym[j]) ** 2, noise[j], k * df, np.abs(Ym[k]) ** 2, noise[k], P)


def _db(x: float) -> float | None:
    return 10 * math.log10(x) if x > 0 else None


@dataclass(frozen=True)
class KindLevel:
    """Empty-bin level of one kind (``odd``, ``even`` or ``mixed``) against the noise.

    Attributes
    ----------
    n_lines : int
        Empty bins of this kind in the band.
    power_db, noise_db : float or None
        Mean ``|Y|^2`` and mean noise variance of the period mean at those bins [dB of the output
        unit squared, unnormalised DFT]; None for a zero mean.
    ratio_db : float or None
        Their ratio [dB]; None when the noise is zero (no ratio to state).
    dominates : bool
        The ratio reaches :data:`DOMINATES_RATIO`.
    """

    n_lines: int
    power_db: float | None
    noise_db: float | None
    ratio_db: float | None
    dominates: bool


@dataclass(frozen=True)
class DistortionSummary:
    """The distortion levels of a periodic record over a band (:func:`summarise_distortion`).

    Attributes
    ----------
    band_hz : tuple of float
        The band the levels are averaged over [Hz], clipped to the excited bins.
    periods : int
        Periods of the record.
    kinds : dict of str to KindLevel
        ``odd`` and ``even`` (odd and odd-odd designs) or ``mixed``, each with empty bins in the band.
    signal_db, signal_noise_db : float or None
        Mean output power and mean noise of the period mean at the excited bins [dB, as
        :attr:`KindLevel.power_db`]; None without an excited bin in the band.
    dominates : bool
        Some kind dominates the noise.
    distortion_below_signal_db : float or None
        How far the largest distortion power (the kind's power minus its noise) lies below the
        output at the excited bins [dB]; None when no kind stands above its noise.
    """

    band_hz: tuple[float, float]
    periods: int
    kinds: Mapping[str, KindLevel]
    signal_db: float | None
    signal_noise_db: float | None
    dominates: bool
    distortion_below_signal_db: float | None

    def to_json(self) -> dict[str, Any]:
        """The summary as model.json's ``diagnostics["frf"][name]["distortion"]``."""
        return {"band_hz": list(self.band_hz), "periods": self.periods,
                "kinds": {k: asdict(v) for k, v in self.kinds.items()},
                "statistic": "mean |Y|^2 at the empty bins over the mean noise variance of the period "
                             f"mean; dominates when >= {DOMINATES_RATIO:g} (distortion power >= noise power)",
                "signal_db": self.signal_db, "signal_noise_db": self.signal_noise_db, "dominates": self.dominates,
                "distortion_below_signal_db": self.distortion_below_signal_db}


def summarise_distortion(d: DistortionLines, band_hz: tuple[float, float] | None = None) -> DistortionSummary:
    """Odd, even (or mixed) distortion against the noise in ``band_hz`` [Hz] (default: all).

    Parameters
    ----------
    d : DistortionLines
        The record's levels (:func:`distortion_lines`).
    band_hz : tuple of float, optional
        ``(lo, hi)`` [Hz], e.g. the fit's band.

    Returns
    -------
    DistortionSummary

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> Y = rng.normal(size=(8, 64)) + 1j * rng.normal(size=(8, 64))
    >>> Y[:, [1, 5, 9, 13, 17, 21, 25, 29, 33, 37, 41]] += 100
    >>> d = distortion_lines(Y, np.arange(1, 42, 4), 64.0, 64)
    >>> s = summarise_distortion(d)
    >>> s.dominates, sorted(s.kinds)
    (False, ['even', 'odd'])
    """
    lo, hi = (-math.inf, math.inf) if band_hz is None else (float(band_hz[0]), float(band_hz[1]))
    inb = (d.freq_hz >= lo) & (d.freq_hz <= hi)
    exb = (d.excited_freq_hz >= lo) & (d.excited_freq_hz <= hi)
    sig = float(np.mean(d.excited_power[exb])) if exb.any() else math.nan
    kinds: dict[str, KindLevel] = {}
    worst = -math.inf
    for kind in ("odd", "even", "mixed"):
        m = inb & (d.kind == kind)
        if not m.any():
            continue
        p, n = float(np.mean(d.power[m])), float(np.mean(d.noise[m]))
        ratio = p / n if n > 0 else math.inf
        kinds[kind] = KindLevel(int(m.sum()), _db(p), _db(n), _db(ratio) if math.isfinite(ratio) else None,
                                bool(ratio >= DOMINATES_RATIO))
        if math.isfinite(sig) and sig > 0 and p > n:
            worst = max(worst, 10 * math.log10((p - n) / sig))
    band = (float(max(lo, d.excited_freq_hz[0])), float(min(hi, d.excited_freq_hz[-1])))
    return DistortionSummary(band, d.periods, kinds, _db(sig) if exb.any() else None,
                             _db(float(np.mean(d.excited_noise[exb]))) if exb.any() else None,
                             any(v.dominates for v in kinds.values()), None if not math.isfinite(worst) else -worst)


def distortion_warning(name: str, s: DistortionSummary) -> str | None:
    """The warning text when distortion dominates the noise, else None."""
    if not s.dominates:
        return None
    parts = [f"{k} {v.ratio_db:.1f} dB above the noise on {v.n_lines} lines" for k, v in s.kinds.items()
             if v.dominates and v.ratio_db is not None]
    parts += [f"{k} above a zero noise on {v.n_lines} lines" for k, v in s.kinds.items()
              if v.dominates and v.ratio_db is None]
    lo, hi = s.band_hz
    return (f"{name}: nonlinear distortion dominates the noise in {lo:.4g}-{hi:.4g} Hz ({'; '.join(parts)}): the FRF is "
            "a best linear approximation at this amplitude and its variance understates the error; lower the "
            "excitation amplitude (saturation, friction) or fit with that in mind")
