r"""The paper's form of the acceleration object ``Ga``, built and factored in one place.

``Ga(s) = Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))``: ``Ka`` [rad/s^2/V] the
low-frequency gain of ``Ga / s^2``, ``wn`` [rad/s] and ``xi`` [1] the resonant pole pair,
``Ta`` [s] the actuator lag (0 when there is none).

:func:`ga_rational` builds the transfer function from the four parameters and
:func:`factor_ga` factors a transfer function back into them, from its poles: the complex pair
(or, overdamped, the two real poles nearest the origin) gives ``wn`` and ``xi``, the fastest
remaining real pole ``-1/Ta``. ``Ka`` is exact, the ratio of the numerator's ``s^2``
coefficient to the denominator's constant term (the limit of ``Ga(s)/s^2`` at ``s = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualdob.lti import Rational

__all__ = ["GA_FORM", "GA_UNITS", "GaForm", "ga_rational", "factor_ga"]

GA_FORM = "Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))"
#: Units of the form's parameters.
GA_UNITS = {"Ka": "rad/s^2/V", "wn": "rad/s", "xi": "1", "Ta": "s"}

#: A pole counts as real when its imaginary part is below this fraction of ``max(1, |p|)``
#: (the roots of a real cubic come back from ``np.roots`` with imaginary parts of order
#: 1e-16 |p| when they are real).
_REAL_REL = 1e-9


@dataclass(frozen=True)
class GaForm:
    """The four parameters of the paper's ``Ga``.

    Attributes
    ----------
    Ka : float
        Gain [rad/s^2/V].
    wn : float
        Resonance [rad/s].
    xi : float
        Damping [1].
    Ta : float
        Actuator lag [s]; 0 when the denominator has no real pole besides the pair.

    Examples
    --------
    >>> GaForm(2e-3, 41.5, 0.35, 3.5e-4).as_dict()["wn"]
    41.5
    """

    Ka: float
    wn: float
    xi: float
    Ta: float

    def as_dict(self) -> dict[str, float]:
        """``{"Ka", "wn", "xi", "Ta"}`` as plain floats."""
        return {"Ka": self.Ka, "wn": self.wn, "xi": self.xi, "Ta": self.Ta}

    def as_array(self) -> np.ndarray:
        """``[Ka, wn, xi, Ta]``."""
        return np.array([self.Ka, self.wn, self.xi, self.Ta])

    def rational(self) -> Rational:
        """The transfer function of these parameters (:func:`ga_rational`)."""
        return ga_rational(self.Ka, self.wn, self.xi, self.Ta)


def ga_rational(Ka: float, wn: float, xi: float, Ta: float) -> Rational:
    """``Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))``, descending powers of ``s``.

    Parameters
    ----------
    Ka : float
        Gain [rad/s^2/V].
    wn : float
        Resonance [rad/s], positive.
    xi : float
        Damping [1].
    Ta : float
        Actuator lag [s]; 0 leaves the quadratic alone.

    Examples
    --------
    >>> g = ga_rational(1.0, 10.0, 0.5, 0.0)
    >>> g.num.tolist(), g.den.tolist()
    ([1.0, 0.0, 0.0], [0.01, 0.1, 1.0])
    """
    quad = np.array([1.0 / wn ** 2, 2.0 * xi / wn, 1.0])
    den = np.polymul(quad, [Ta, 1.0]) if Ta else quad
    return Rational(np.array([float(Ka), 0.0, 0.0]), den)


def factor_ga(ga: Rational, *, strict: bool = False, any_zeros: bool = False) -> GaForm:
    """Factor ``ga`` into the paper's form (module docstring).

    Parameters
    ----------
    ga : Rational
        A transfer function with a double zero at ``s = 0`` and a resonant pole pair.
    strict : bool
        Also require exactly that form: numerator ``b s^2``, cubic denominator with a real
        pole (so that ``ga_rational(*factor_ga(ga).as_array())`` is ``ga``).
    any_zeros : bool
        Read the poles only, whatever the numerator: a ``Ga~`` of another structure (the
        ``modes`` of a motor with a flexible load has no zero at the origin) still has a
        resonant pair and a lag. ``Ka``, the paper's gain, is then NaN.

    Returns
    -------
    GaForm

    Raises
    ------
    ValueError
        No double zero at the origin, a pole at the origin, no resonant pole pair, a pair that
        is not stable, or (``strict``) not exactly of the form.

    Examples
    --------
    >>> f = factor_ga(ga_rational(2e-3, 41.5, 0.35, 3.5e-4), strict=True)
    >>> round(f.wn, 9), round(f.xi, 9), round(f.Ta * 1e4, 9)
    (41.5, 0.35, 3.5)
    """
    num = np.asarray(ga.num, float)
    den = np.asarray(ga.den, float)
    k = num.size - np.trim_zeros(num, "b").size      # zeros at the origin
    if not any_zeros and (k != 2 or num.size < 3):
        raise ValueError(f"Ga~ has {k} zero(s) at s = 0, not 2; expected {GA_FORM}")
    if den[-1] == 0:
        raise ValueError(f"Ga~ has a pole at s = 0; expected {GA_FORM}")
    if strict and (num.size != 3 or den.size != 4):
        raise ValueError(f"not of the form b s^2 / (a3 s^3 + a2 s^2 + a1 s + a0): {GA_FORM}")
    p = ga.poles()
    is_real = np.abs(p.imag) <= _REAL_REL * np.maximum(1.0, np.abs(p))
    cplx = p[~is_real & (p.imag > 0)]
    real = np.sort(p[is_real].real)                  # ascending: the fastest stable pole first
    if cplx.size:
        z = cplx[0]
        wn = float(abs(z))
        xi = float(-z.real / wn)
        rest = real
    elif real.size >= 2:
        r1, r2 = real[-1], real[-2]                  # overdamped: the two slowest real poles
        if r1 * r2 <= 0:
            # real poles of opposite signs (or one at 0) are the quadratic's negative
            # discriminant side, not an overdamped pair: wn^2 = r1 r2 <= 0 has no real root, and a
            # linear start of a fit (sysid.fit) can land there on a distorted record
            raise ValueError(f"Ga~'s two slowest real poles {r2:.4g} and {r1:.4g} rad/s are not a stable pair")
        wn = float(np.sqrt(r1 * r2))
        xi = float(-(r1 + r2) / (2 * wn))
        rest = real[:-2]
    else:
        raise ValueError(f"Ga~ has no resonant pole pair; expected {GA_FORM}")
    if not (wn > 0 and np.isfinite(wn)) or xi <= 0:
        raise ValueError(f"Ga~'s resonant pole pair is not stable (wn {wn:.4g} rad/s, xi {xi:.4g})")
    if rest.size and rest[0] >= 0:
        raise ValueError(f"Ga~'s real pole {rest[0]:.4g} rad/s is not stable")
    if strict and rest.size != 1:
        raise ValueError(f"the cubic denominator has no real pole besides the pair: {GA_FORM}")
    Ta = float(-1.0 / rest[0]) if rest.size else 0.0
    Ka = float(num[-3] / den[-1]) if k == 2 and num.size >= 3 else float("nan")
    return GaForm(Ka=Ka, wn=wn, xi=xi, Ta=Ta)
