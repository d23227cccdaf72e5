r"""The velocity object ``Gv = w/v``: the object the velocity experiment measures.

With the acceleration and velocity loops closed and no observer (DESIGN.md §2),
``Gv = (Ga Ca Cv / s) / (1 + Ga Ca + Ga Ca Cv / s)``. Written with ``Ga = Ng/Dg`` etc.:
``Gv = Ng Nc Nv / (s (Dg Dc Dv + Ng Nc Dv) + Ng Nc Nv)``. The constant terms of numerator and
denominator are then the same number, so while both are zero (``Ga`` has two zeros at the
origin) a common factor ``s`` is cancelled exactly: the paper's ``Ga`` leaves ``Gv`` one zero at
``s = 0`` and no pole there.
"""

from __future__ import annotations

import numpy as np

from dualdob.lti import Rational, pade_delay

__all__ = ["velocity_object", "velocity_response", "derived_gp", "DERIVED_GP_FORM", "DERIVED_PADE_ORDER"]

#: Padé order of a plant dead time inside the derived ``Gp~`` (a model must stay rational): its
#: error ``|e^{-j w tau} - P_3(j w tau)|`` is 1e-12 at ``w tau = 0.1`` and 1e-5 at ``w tau = 1``
#: (measured), so over the velocity loop's band (``w tau`` ~ 0.1 for a 0.4 ms dead time at 40 Hz)
#: the rational model and the exact algebra agree to far below any measurement.
DERIVED_PADE_ORDER = 3

#: The ``form`` a model file records for :func:`derived_gp`.
DERIVED_GP_FORM = "velocity_object(Ga~, Ca, Cv) / s  (w/v = (Ga~ Ca Cv/s) / (1 + Ga~ Ca + Ga~ Ca Cv/s))"


def velocity_object(Ga: Rational, Ca: Rational, Cv: Rational) -> Rational:
    """``w/v`` [1] of the three-loop inner loops (module docstring), common zeros at ``s = 0`` cancelled.

    Parameters
    ----------
    Ga : Rational
        Acceleration object ``u -> a`` [rad/s^2/V] (no hold delay).
    Ca : Rational
        Acceleration controller [V/(rad/s^2)].
    Cv : Rational
        Velocity controller [(rad/s^2)/(rad/s)].

    Returns
    -------
    Rational

    Examples
    --------
    >>> one = Rational([1.0], [1.0])
    >>> g = velocity_object(Rational([1.0, 0.0, 0.0], [1.0]), one, one)   # Ga = s^2: s / (s^2 + s + 1)
    >>> g.num.tolist(), g.den.tolist()
    ([1.0, 0.0], [1.0, 1.0, 1.0])
    """
    pm = np.polymul
    num = pm(pm(Ga.num, Ca.num), Cv.num)
    den = np.polyadd(pm([1.0, 0.0], np.polyadd(pm(pm(Ga.den, Ca.den), Cv.den), pm(pm(Ga.num, Ca.num), Cv.den))), num)
    while num.size > 1 and den.size > 1 and num[-1] == 0 and den[-1] == 0:
        num, den = num[:-1], den[:-1]
    return Rational(num, den)


def velocity_response(Ga: Rational, Ca: Rational, Cv: Rational, w_rad_s: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
    """``w/v`` at ``w_rad_s`` [rad/s] of :func:`velocity_object`, with an exact dead time ``delay_s`` [s]
    of the plant (``Ga e^{-s delay_s}``, which no rational gives).

    ``w/v = L / (1 + Ga Ca e^{-s tau} + L)``, ``L = Ga Ca Cv e^{-s tau} / s``; without a delay the
    response of :func:`velocity_object` itself.

    Examples
    --------
    >>> one = Rational([1.0], [1.0])
    >>> ga = Rational([1.0, 0.0, 0.0], [1.0])
    >>> w = np.array([0.5, 2.0])
    >>> bool(np.allclose(velocity_response(ga, one, one, w), velocity_object(ga, one, one).freqresp(w)))
    True
    """
    w = np.asarray(w_rad_s, float)
    if not delay_s:
        return velocity_object(Ga, Ca, Cv).freqresp(w)
    s = 1j * w
    gc = Ga.freqresp(w) * Ca.freqresp(w) * np.exp(-s * delay_s)
    L = gc * Cv.freqresp(w) / s
    return L / (1.0 + gc + L)


def derived_gp(Ga: Rational, Ca: Rational, Cv: Rational, delay_s: float = 0.0) -> Rational:
    """``Gp~ = (w/v)/s`` [rad per rad/s] with ``w/v`` the :func:`velocity_object` of ``Ga``, ``Ca``, ``Cv``.

    The velocity loop's model when no velocity experiment measured it: exact loop algebra, no
    free parameter (the ``derived`` form of ``Gp~``, DESIGN.md §2). A plant dead time ``delay_s``
    [s] enters as its Padé approximant of order :data:`DERIVED_PADE_ORDER` on ``Ga``.

    Examples
    --------
    >>> one = Rational([1.0], [1.0])
    >>> g = derived_gp(Rational([1.0, 0.0, 0.0], [1.0]), one, one)   # s / (s (s^2 + s + 1))
    >>> g.num.tolist(), g.den.tolist()
    ([1.0, 0.0], [1.0, 1.0, 1.0, 0.0])
    """
    g = velocity_object(Ga * pade_delay(delay_s, DERIVED_PADE_ORDER) if delay_s else Ga, Ca, Cv)
    return Rational(g.num, np.polymul(g.den, [1.0, 0.0]))
