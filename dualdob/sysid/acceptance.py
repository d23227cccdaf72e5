r"""Acceptance of a fit by figures that do not scale with the noise level: the relative residual over
the fitted band and a runs test for systematic residuals.

``fit %`` (:func:`dualdob.sysid.validate.fit_percent`, MATLAB ``compare``'s normalised
root-mean-square fit, here on the complex lines)::

    fit = 100 (1 - ||H - G|| / ||H - mean(H)||)

``median_rel_error``: the median over the band's lines of ``|H_k - G_k| / |H_k|``; it weighs every
line alike, so a fit that matches a resonance peak but misses a decade of the band by 20 dB
still shows it (``fit %`` is dominated by the largest lines).

Runs test (Wald–Wolfowitz) over frequency: the signs of ``Re((H - G)/G)`` (the magnitude error)
and of ``Im((H - G)/G)`` (the phase error), each ordered by frequency. With ``n1`` positive and
``n2`` negative signs (``n = n1 + n2``) and ``R`` runs, under independent residuals
``E R = 2 n1 n2 / n + 1`` and ``var R = 2 n1 n2 (2 n1 n2 - n) / (n^2 (n - 1))``; too few runs
(``z = (R - E R)/sd``, one-sided normal ``p``) mean a systematic misfit. The two tests are
combined by Bonferroni (``p = 2 min(p_re, p_im)``).

A fit is refused when ``median_rel_error > MEDIAN_REL_MAX`` (0.25: beyond 2 dB on half the
lines), when ``fit % < FIT_MIN`` (50 %), or when its residuals are systematic
(``p < RUNS_P_MIN`` = 1e-3) *and* larger than ``SYSTEMATIC_REL_MIN`` (0.03, about 0.26 dB, the
level below which a structural misfit is immaterial to a tuned observer and every real rig has
one). ``chi2/dof`` is reported and widens the intervals (:mod:`dualdob.sysid.wls`) but is no
criterion: it grows without bound with the record length for any model error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.stats

from .validate import fit_percent

__all__ = ["Acceptance", "assess", "median_rel_error", "runs_test", "MEDIAN_REL_MAX", "FIT_MIN",
           "RUNS_P_MIN", "SYSTEMATIC_REL_MIN"]

MEDIAN_REL_MAX = 0.25
FIT_MIN = 50.0
RUNS_P_MIN = 1e-3
SYSTEMATIC_REL_MIN = 0.03


def median_rel_error(H: np.ndarray, G: np.ndarray) -> float:
    """Median over the lines of ``|H - G| / |H|``."""
    H, G = np.asarray(H, complex), np.asarray(G, complex)
    return float(np.median(np.abs(H - G) / np.maximum(np.abs(H), 1e-300)))


def _runs_p(x: np.ndarray) -> tuple[float, int, float]:
    s = np.sign(x[x != 0])
    n1, n2 = int(np.sum(s > 0)), int(np.sum(s < 0))
    n = n1 + n2
    if n1 == 0 or n2 == 0:
        return (0.0 if n >= 8 else 1.0), 1, 1.0
    R = 1 + int(np.sum(s[1:] != s[:-1]))
    mu = 2.0 * n1 * n2 / n + 1
    var = 2.0 * n1 * n2 * (2.0 * n1 * n2 - n) / (n**2 * (n - 1))
    z = (R - mu) / math.sqrt(var) if var > 0 else 0.0
    return float(scipy.stats.norm.cdf(z)), R, mu


def runs_test(H: np.ndarray, G: np.ndarray) -> dict[str, Any]:
    """Runs test of the signs of the relative residual's real and imaginary parts (module docstring).

    Returns ``{"p_value", "runs_re", "expected_re", "runs_im", "expected_im"}``.

    Examples
    --------
    >>> import numpy as np
    >>> H = np.ones(40) * (1 + 0.1 * np.where(np.arange(40) < 20, 1, -1))   # one change of sign
    >>> runs_test(H, np.ones(40))["p_value"] < 1e-3
    True
    """
    rel = (np.asarray(H, complex) - np.asarray(G, complex)) / np.asarray(G, complex)
    p_re, r_re, m_re = _runs_p(rel.real)
    p_im, r_im, m_im = _runs_p(rel.imag)
    return {"p_value": float(min(1.0, 2 * min(p_re, p_im))), "runs_re": r_re, "expected_re": m_re,
            "runs_im": r_im, "expected_im": m_im}


@dataclass(frozen=True)
class Acceptance:
    """Acceptance figures of one fit (module docstring)."""

    fit_percent: float
    median_rel_error: float
    runs_p_value: float
    accepted: bool
    reasons: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"fit_percent": self.fit_percent, "median_rel_error": self.median_rel_error,
                "runs_p_value": self.runs_p_value, "accepted": self.accepted, "reasons": list(self.reasons),
                "rule": (f"refused when median |H-G|/|H| > {MEDIAN_REL_MAX:g}, fit % < {FIT_MIN:g}, or runs-test "
                         f"p < {RUNS_P_MIN:g} with median relative error > {SYSTEMATIC_REL_MIN:g}")}


def assess(H: np.ndarray, G: np.ndarray, *, name: str = "Ga", structure: str = "") -> Acceptance:
    """Accept or refuse the fit ``G`` of the lines ``H`` (module docstring), with the reasons."""
    fp = fit_percent(H, G)
    mr = median_rel_error(H, G)
    rt = runs_test(H, G)
    why: list[str] = []
    label = f"{name} fit" + (f" ({structure})" if structure else "")
    if mr > MEDIAN_REL_MAX:
        why.append(f"{label}: median relative residual {100 * mr:.3g} % over the band (> {100 * MEDIAN_REL_MAX:g} %)")
    if not (fp >= FIT_MIN):
        why.append(f"{label}: fit {fp:.3g} % (< {FIT_MIN:g} %)")
    if rt["p_value"] < RUNS_P_MIN and mr > SYSTEMATIC_REL_MIN:
        why.append(f"{label}: systematic residuals (runs test p = {rt['p_value']:.2g}; {rt['runs_re']} and "
                   f"{rt['runs_im']} runs of sign where {rt['expected_re']:.3g} are expected) of median "
                   f"{100 * mr:.3g} %")
    return Acceptance(fp, mr, rt["p_value"], not why, tuple(why))
