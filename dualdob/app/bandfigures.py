"""The band figures of a design on one plant: ``20 log10 |E_dual/E_0|`` [dB], band average and worst.

The tuner's metric (:data:`dualdob.tuning.problem.N_BAND` log-spaced in-band frequencies,
:func:`dualdob.loops.algebra.frequency_grid`), evaluated with the exact loop algebra on the
plant and observer models of the platform it is given. The demo prints it on the simulated
platform's true plant, and the report shows it there beside design.json's figures on the model,
so both quote one number for one plant on one grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from dualdob.loops.algebra import LoopBlocks, frequency_grid, hz_to_rad, loop_response
from dualdob.platform import Design, Platform
from dualdob.tuning.problem import N_BAND

__all__ = ["BandFigures", "band_figures"]


@dataclass(frozen=True)
class BandFigures:
    """One design's rejection figures on one plant.

    Attributes
    ----------
    band_hz : (float, float)
        The band [Hz].
    band_average_db : float
        Mean of ``20 log10 |E_dual/E_0|`` over the band's grid [dB].
    worst_db : float
        Its largest value there [dB].
    worst_freq_hz : float
        Where [Hz].
    at_freqs_hz : ndarray
        The frequencies asked for [Hz].
    at_db : ndarray
        ``20 log10 |E_dual/E_0|`` there [dB].
    n_band : int
        Points of the band's grid.
    """

    band_hz: tuple[float, float]
    band_average_db: float
    worst_db: float
    worst_freq_hz: float
    at_freqs_hz: np.ndarray
    at_db: np.ndarray
    n_band: int


def band_figures(platform: Platform, design: Design, band_hz: tuple[float, float],
                 freqs_hz: Sequence[float] | np.ndarray = (), n_band: int = N_BAND) -> BandFigures:
    """``20 log10 |E_dual/E_0|`` of ``design`` on ``platform`` over the band and at ``freqs_hz``.

    Parameters
    ----------
    platform : Platform
        The plant (``Ga``, ``Gp``, delays) and, where ``design`` carries none, the observers'
        models ``Ga~``, ``Gp~``.
    design : Design
    band_hz : (float, float)
        Band [Hz]; its grid is ``n_band`` log-spaced points, both edges included (the tuner's).
    freqs_hz : sequence of float, optional
        Further frequencies [Hz] to report the figure at.
    n_band : int

    Returns
    -------
    BandFigures

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> b = band_figures(p, p.design("paper"), (1.0, 20.0), [10.0])
    >>> round(b.band_average_db, 2), round(b.worst_db, 2), round(float(b.at_db[0]), 2)
    (-2.69, 5.19, -9.43)
    """
    fr = np.asarray(freqs_hz, dtype=float).reshape(-1)
    fb = frequency_grid(band_hz[0], band_hz[1], n_band)
    r = loop_response(LoopBlocks.from_platform(platform, design), hz_to_rad(np.concatenate([fr, fb])))
    x = 20 * np.log10(np.abs(r.Edual / r.E0))
    xb: Any = x[fr.size:]
    i = int(np.argmax(xb))
    return BandFigures((float(band_hz[0]), float(band_hz[1])), float(xb.mean()), float(xb[i]), float(fb[i]), fr,
                       x[: fr.size], int(n_band))
