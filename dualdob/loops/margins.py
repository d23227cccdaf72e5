"""Classical gain and phase margins of each loop of the nested structure.

Each loop is broken at one point with the loops inside it closed (and the observers
included, so the dual-DOB margins differ from the three-loop ones):

* acceleration loop, broken at ``u``: ``L_a = Ga (Ca + Cfa) / (1 - Ga~ Cfa)``;
* velocity loop, broken at ``v`` before ``Cv`` with the acceleration loop closed:
  ``L_v = Ga Ca Cv / (s A_a)`` with ``A_a = 1 + Ga Ca + (Ga - Ga~) Cfa``;
* position loop, broken at ``v`` with both inner loops closed:
  ``L_p = (Cp + Cfp) D B / (A Dp)``.

Margins are read off a dense logarithmic frequency grid (delays make the loops
irrational): the phase is unwrapped from the lowest frequency, crossings are located by
linear interpolation in log-frequency, and the smallest margin over all crossings is
reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .algebra import Grid, LoopBlocks, frequency_grid, hz_to_rad, loop_terms

__all__ = ["LoopMargins", "margins_from_response", "loop_margins"]


@dataclass(frozen=True)
class LoopMargins:
    """Stability margins of one loop.

    Attributes
    ----------
    gain_margin_db : float
        Smallest gain margin over the phase crossovers [dB] (``inf`` when the phase never
        crosses -180 deg + k 360 deg on the grid).
    phase_crossover_hz : float
        Frequency of that phase crossover [Hz] (``nan`` if none).
    phase_margin_deg : float
        Smallest phase margin over the gain crossovers [deg] (``inf`` if ``|L|`` never crosses 1).
    gain_crossover_hz : float
        Frequency of that gain crossover [Hz] (``nan`` if none).
    """

    gain_margin_db: float
    phase_crossover_hz: float
    phase_margin_deg: float
    gain_crossover_hz: float

    def to_dict(self) -> dict[str, float | None]:
        def clean(x: float) -> float | None:
            return None if not np.isfinite(x) else float(x)
        return {
            "gain_margin_db": clean(self.gain_margin_db),
            "phase_crossover_hz": clean(self.phase_crossover_hz),
            "phase_margin_deg": clean(self.phase_margin_deg),
            "gain_crossover_hz": clean(self.gain_crossover_hz),
        }


def _interp_log(f: np.ndarray, y: np.ndarray, i: int, level: float) -> float:
    """Log-frequency where ``y`` crosses ``level`` between samples ``i`` and ``i + 1``."""
    y0, y1 = y[i], y[i + 1]
    t = 0.0 if y1 == y0 else (level - y0) / (y1 - y0)
    return float(np.exp(np.log(f[i]) + t * (np.log(f[i + 1]) - np.log(f[i]))))


def margins_from_response(f_hz: np.ndarray, L: np.ndarray) -> LoopMargins:
    """Margins from a loop frequency response on an increasing grid.

    Parameters
    ----------
    f_hz : ndarray
        Increasing frequencies [Hz], dense enough to resolve the phase.
    L : ndarray of complex
        Loop transfer at ``f_hz``.
    """
    f_hz = np.asarray(f_hz, float)
    L = np.asarray(L, complex)
    mag_db = 20 * np.log10(np.abs(L))
    ph = np.degrees(np.unwrap(np.angle(L)))
    pm, f_pm = np.inf, np.nan
    idx = np.flatnonzero(np.sign(mag_db[:-1]) * np.sign(mag_db[1:]) < 0)
    for i in idx:
        fc = _interp_log(f_hz, mag_db, i, 0.0)
        phc = np.interp(np.log(fc), np.log(f_hz[i:i + 2]), ph[i:i + 2])
        margin = (phc + 180.0) % 360.0
        margin = margin - 360.0 if margin > 180.0 else margin
        if abs(margin) < abs(pm):
            pm, f_pm = margin, fc
    gm, f_gm = np.inf, np.nan
    # phase crossings of -180 + k 360
    shifted = (ph + 180.0) / 360.0
    k = np.floor(shifted)
    idx = np.flatnonzero(k[:-1] != k[1:])
    for i in idx:
        level = max(k[i], k[i + 1]) * 360.0 - 180.0
        fc = _interp_log(f_hz, ph, i, level)
        magc = np.interp(np.log(fc), np.log(f_hz[i:i + 2]), mag_db[i:i + 2])
        if -magc < gm or not np.isfinite(gm):
            if abs(-magc) < abs(gm):
                gm, f_gm = -magc, fc
    return LoopMargins(float(gm), float(f_gm), float(pm), float(f_pm))


def loop_margins(blocks: LoopBlocks, *, f_min_hz: float = 0.01, f_max_hz: float | None = None,
                 n: int = 20000) -> dict[str, LoopMargins]:
    """Margins of the acceleration, velocity and position loops (see module docstring).

    Parameters
    ----------
    blocks : LoopBlocks
    f_min_hz, f_max_hz : float
        Grid limits [Hz]; ``f_max_hz`` defaults to 1 / (2 * plant hold delay * 2), i.e.
        the fast loop's Nyquist frequency when the hold delay is half a sample, else 5 kHz.
    n : int
        Grid points.

    Returns
    -------
    dict
        ``{"acceleration": LoopMargins, "velocity": ..., "position": ...}``.
    """
    if f_max_hz is None:
        f_max_hz = 1.0 / (4.0 * blocks.plant_delay_s) if blocks.plant_delay_s > 0 else 5000.0
    f = frequency_grid(f_min_hz, f_max_hz, n)
    g = Grid.build(blocks, hz_to_rad(f))
    s = g.s
    t = loop_terms(g, blocks.Cfa(s), blocks.Cfp(s), GpmCfp=(blocks.Gp_model * blocks.Cfp)(s))
    GaCaCv_s = g.Ga * g.Ca * g.Cv / s
    return {
        "acceleration": margins_from_response(f, g.Ga * (g.Ca + t.Cfa) / t.Da),
        "velocity": margins_from_response(f, GaCaCv_s / (t.A - GaCaCv_s)),
        "position": margins_from_response(f, (g.Cp + t.Cfp) * g.D * g.B / (t.A * t.Dp)),
    }
