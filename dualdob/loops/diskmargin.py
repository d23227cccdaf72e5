r"""Balanced disk margins at the three loop-breaking points of the dual-DOB structure.

Break the loop at a controller's output, inject ``x_in`` on the plant side and read the
controller's output ``x_out``: ``L = -x_out / x_in`` and ``S = 1 / (1 + L)`` (DESIGN.md §9).
The observers' model paths (``Ga~ u``, ``Gp~ D~ v``) belong to the controller, so they stay
closed. From the closed forms of :mod:`dualdob.loops.algebra`, with
``A1 = 1 + Ga Ca + (Ga - Ga~) Cfa = A - s B`` (because ``B = Ga Ca Cv / s^2``):

============  =====================================================  ================
point         loop transfer ``L``                                    ``S = 1/(1+L)``
============  =====================================================  ================
``u``         ``Ga (Ca + Cfa + Ca Cv/s + Ca Cv (Cp+Cfp) D/(s^2 Dp)) / Da``  ``Da Dp / Den``
``r_a``       ``Ga Ca Cv (1/s + (Cp+Cfp) D/(s^2 Dp)) / A1``          ``A1 Dp / Den``
``v``         ``(Cp + Cfp) D B / (A Dp)``                            ``A Dp / Den``
============  =====================================================  ================

with ``Den = A Dp + (Cp + Cfp) D B``. Derivation for ``u`` (the others are the same steps):
the controller gives ``u_out Da = Ca Cv (v - w_m) - (Ca + Cfa) a_m``, the plant driven by
``u_in`` gives ``a_m = Ga u_in``, ``w_m = Ga u_in / s``, ``th_m = D Ga u_in / s^2`` and the
position loop ``v Dp = -(Cp + Cfp) th_m``; so ``-u_out/u_in`` is the first row and
``1 + L = [Da Dp + Ga (Ca + Cfa) Dp + Ga Ca Cv Dp / s + (Cp + Cfp) D B] / (Da Dp)``, whose
numerator is ``A Dp + (Cp + Cfp) D B = Den`` (``Da + Ga Cfa = 1 + (Ga - Ga~) Cfa``).
Setting ``Cfa = Cfp = 0`` gives the three loops' own sensitivities.

Balanced disk margin (skew 0; Seiler, Packard and Gahinet, "An introduction to disk margins",
IEEE Control Systems Magazine 40(5), 2020):

.. math::

    \alpha = 1 / \max_\omega |S(j\omega) - 1/2| ,

the loop tolerating simultaneous gain changes in ``[(2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha)]``
and phase changes ``+-2 atan(alpha/2)``: the disk gain margin is
``20 log10((2 + alpha)/(2 - alpha))`` dB (infinite for ``alpha >= 2``) and the disk phase margin
``2 atan(alpha/2)`` (capped at 90 deg for ``alpha >= 2``, as ``control.disk_margins`` does). A
disk margin says something only about a loop that is nominally stable: check that first
(:func:`dualdob.loops.closedloop.continuous_stability`, :func:`dualdob.sim.multirate_stability`).

Grid. The CCD delay turns the phase of ``D`` once every ``1/tau = 40 Hz`` and the peaks of
``|S - 1/2|`` sit between a few Hz and the CCD Nyquist frequency, so the maximum is taken on a
log grid up to the fast Nyquist frequency (:func:`dualdob.loops.analysis.dense_grid_hz`) and
then refined by a bounded scalar search on the exact closed form between the neighbours of the
grid maximum (scipy ``minimize_scalar``), so the figure does not depend on the grid density.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from .algebra import LoopBlocks, LoopResponse, loop_response

__all__ = ["BREAK_POINTS", "DiskMargin", "DiskMargins", "point_sensitivities", "disk_gm_pm",
           "alpha_for_margins", "disk_margins"]

#: Loop-breaking points: acceleration command ``u``, acceleration reference ``r_a`` (Cv's
#: output), velocity command ``v`` (output of Cp and Cfp).
BREAK_POINTS = ("u", "r_a", "v")


def point_sensitivities(resp: LoopResponse) -> dict[str, np.ndarray]:
    """Sensitivities ``S`` at :data:`BREAK_POINTS` from the closed forms (module docstring).

    Parameters
    ----------
    resp : LoopResponse
        Closed-loop responses at ``resp.w`` [rad/s].

    Returns
    -------
    dict of str to ndarray of complex
        ``{"u": Da Dp / Den, "r_a": A1 Dp / Den, "v": A Dp / Den}``.
    """
    s = 1j * resp.w
    A1 = resp.A - s * resp.B
    return {"u": resp.Da * resp.Dp / resp.Den, "r_a": A1 * resp.Dp / resp.Den, "v": resp.A * resp.Dp / resp.Den}


def disk_gm_pm(alpha: Any) -> tuple[np.ndarray, np.ndarray]:
    """Disk gain margin [dB] and phase margin [deg] of a balanced disk margin ``alpha``.

    Examples
    --------
    >>> gm, pm = disk_gm_pm(2 / 3)    # a gain factor of 2 either way
    >>> round(float(gm), 2), round(float(pm), 1)
    (6.02, 36.9)
    """
    a = np.asarray(alpha, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        gm = np.where(a < 2.0, 20.0 * np.log10((2.0 + a) / (2.0 - a)), np.inf)
    pm = np.degrees(2.0 * np.arctan(np.minimum(a, 2.0) / 2.0))
    return gm, pm


def alpha_for_margins(gm_db: float | None = None, pm_deg: float | None = None) -> float:
    """Smallest balanced disk margin ``alpha`` giving at least ``gm_db`` [dB] and ``pm_deg`` [deg].

    Examples
    --------
    >>> round(alpha_for_margins(6.0, 30.0), 3)
    0.665
    >>> round(alpha_for_margins(pm_deg=30.0), 3)
    0.536
    """
    a = 0.0
    if gm_db is not None and gm_db > 0:
        g = 10.0 ** (gm_db / 20.0)
        a = max(a, 2.0 * (g - 1.0) / (g + 1.0))
    if pm_deg is not None and pm_deg > 0:
        if pm_deg >= 90.0:
            return 2.0
        a = max(a, 2.0 * np.tan(np.radians(pm_deg) / 2.0))
    return float(a)


@dataclass(frozen=True)
class DiskMargin:
    """Balanced disk margin at one loop-breaking point.

    Attributes
    ----------
    point : str
        One of :data:`BREAK_POINTS`.
    alpha : float
        ``1 / max |S - 1/2|``.
    gain_margin_db : float
        Disk gain margin [dB] (``inf`` when ``alpha >= 2``).
    phase_margin_deg : float
        Disk phase margin [deg].
    freq_hz : float
        Frequency of ``max |S - 1/2|`` [Hz].
    s_peak : float
        ``max |S|`` on the grid (the modulus margin is ``1 / s_peak``).
    """

    point: str
    alpha: float
    gain_margin_db: float
    phase_margin_deg: float
    freq_hz: float
    s_peak: float

    def to_dict(self) -> dict[str, float | str | None]:
        """JSON-ready (``inf`` as ``None``)."""
        def clean(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None
        return {"point": self.point, "alpha": clean(self.alpha), "gain_margin_db": clean(self.gain_margin_db),
                "phase_margin_deg": clean(self.phase_margin_deg), "freq_hz": clean(self.freq_hz),
                "s_peak": clean(self.s_peak)}


@dataclass(frozen=True)
class DiskMargins:
    """Disk margins at every loop-breaking point of one structure.

    Attributes
    ----------
    points : dict of str to DiskMargin
        Keyed by :data:`BREAK_POINTS`.
    structure : str
        ``"dual_dob"`` or ``"three_loop"`` (no observers).
    """

    points: dict[str, DiskMargin]
    structure: str

    def __getitem__(self, point: str) -> DiskMargin:
        return self.points[point]

    def to_dict(self) -> dict[str, Any]:
        """``{"structure": ..., "u": {...}, "r_a": {...}, "v": {...}}``."""
        out: dict[str, Any] = {"structure": self.structure}
        out.update({k: v.to_dict() for k, v in self.points.items()})
        return out


def _refine(blocks: LoopBlocks, point: str, f_lo: float, f_hi: float, f0: float, v0: float,
            pade_order: int | None) -> tuple[float, float]:
    """Maximise ``|S - 1/2|`` over ``[f_lo, f_hi]`` [Hz] (log-frequency, bounded Brent)."""
    def neg(x: float) -> float:
        r = loop_response(blocks, np.array([2 * np.pi * np.exp(x)]), pade_order=pade_order)
        return -float(np.abs(point_sensitivities(r)[point][0] - 0.5))
    res = scipy.optimize.minimize_scalar(neg, bounds=(np.log(f_lo), np.log(f_hi)), method="bounded",
                                         options={"xatol": 1e-6})
    if res.success and -res.fun > v0:
        return float(np.exp(res.x)), float(-res.fun)
    return f0, v0


def disk_margins(blocks: LoopBlocks, f_hz: Any, *, resp: LoopResponse | None = None,
                 refine: bool = True, pade_order: int | None = None) -> DiskMargins:
    """Balanced disk margins at ``u``, ``r_a`` and ``v`` of ``blocks`` (module docstring).

    Parameters
    ----------
    blocks : LoopBlocks
        The loop (``Cfa = Cfp = 0`` for the three loops).
    f_hz : array_like
        Increasing evaluation grid [Hz], all > 0, up to the fast Nyquist frequency.
    resp : LoopResponse, optional
        ``loop_response(blocks, 2 pi f_hz)`` if already computed.
    refine : bool
        Refine each maximum between its grid neighbours on the exact closed form.
    pade_order : int, optional
        Evaluate the delays as Padé approximants of this order (to compare with a rational
        realisation, e.g. ``control.disk_margins``); exact delays when omitted.

    Returns
    -------
    DiskMargins

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.loops.analysis import dense_grid_hz
    >>> p = load_platform()
    >>> dm = disk_margins(LoopBlocks.from_platform(p, None), dense_grid_hz(p))
    >>> round(dm["v"].phase_margin_deg)
    44
    """
    f = np.asarray(f_hz, dtype=float)
    r = resp if resp is not None else loop_response(blocks, 2 * np.pi * f, pade_order=pade_order)
    sens = point_sensitivities(r)
    out: dict[str, DiskMargin] = {}
    for pt in BREAK_POINTS:
        d = np.abs(sens[pt] - 0.5)
        i = int(np.nanargmax(d))
        fm, vm = float(f[i]), float(d[i])
        if refine and f.size > 2:
            lo, hi = f[max(i - 1, 0)], f[min(i + 1, f.size - 1)]
            if hi > lo:
                fm, vm = _refine(blocks, pt, float(lo), float(hi), fm, vm, pade_order)
        alpha = 1.0 / vm if vm > 0 else np.inf
        gm, pm = disk_gm_pm(alpha)
        out[pt] = DiskMargin(pt, float(alpha), float(gm), float(pm), fm, float(np.nanmax(np.abs(sens[pt]))))
    structure = "three_loop" if blocks.Cfa.is_zero and blocks.Cfp.is_zero else "dual_dob"
    return DiskMargins(out, structure)
