r"""Synthetic data with a known truth: the pieces every generator of the project shares.

* :func:`noisy_frf`: a plant's FRF on given lines with seeded relative noise
  ``H = G(j w) (1 + sd (e1 + j e2))``, ``e1, e2`` standard normal, and the variance of that
  noise, ``2 (sd |G|)^2`` per line (the model files of :func:`dualdob.tuning.synthetic_model_file`);
  :func:`relative_noise` the same noise on any response (a structure's, a sampled one's).
* :func:`paper_ga_model`: ``Ga~`` of the paper's form with given parameters as a fitted model
  (a model file's ``Ga``).
* :func:`plant_truth`: the ``/truth`` of a sweep file made from known ``Ga~`` and ``Gv``
  (:func:`dualdob.sysid.synthetic.synthetic_sweep` and :func:`dualdob.sim.sweep_experiments`):
  the coefficients, and ``Ka, wn, xi, Ta`` when ``Ga~`` is of the paper's form.

The time series themselves are made where their physics is: the analytic or ZOH responses of
:mod:`dualdob.sysid.synthetic`, the closed-loop simulation of :mod:`dualdob.sim`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dualdob.gaform import GA_FORM, GA_UNITS, factor_ga, ga_rational
from dualdob.lti import Rational
from dualdob.modelfile import FittedModel, Param
from dualdob.sweepfile import FRFData

__all__ = ["noisy_frf", "relative_noise", "paper_ga_model", "plant_truth"]


def noisy_frf(g: Rational, freq_hz: np.ndarray, *, relative_sd: float, seed: int = 0) -> FRFData:
    """The FRF of ``g`` on the lines ``freq_hz`` [Hz] with seeded relative noise.

    Parameters
    ----------
    g : Rational
        The true plant (any units; the FRF carries them).
    freq_hz : array
        Lines [Hz].
    relative_sd : float
        ``sd`` of each of the real and imaginary parts of the relative error [1].
    seed : int
        Seed of ``numpy.random.default_rng``: ``e1`` is its first ``len(freq_hz)`` normal draws,
        ``e2`` the next.

    Returns
    -------
    FRFData
        ``H = G (1 + sd (e1 + j e2))``, coherence 1, variance ``2 (sd |G|)^2`` (the expected
        ``|H - G|^2``).

    Examples
    --------
    >>> g = Rational(np.array([1.0]), np.array([1.0, 1.0]))
    >>> d = noisy_frf(g, np.array([0.1, 1.0]), relative_sd=0.0)
    >>> np.round(d.H, 3).tolist(), d.variance.tolist()
    ([(0.717-0.45j), (0.025-0.155j)], [0.0, 0.0])
    """
    f = np.asarray(freq_hz, float)
    H, variance = relative_noise(g(2j * np.pi * f), relative_sd=relative_sd, seed=seed)
    return FRFData(f, H, np.ones(f.size), variance)


def relative_noise(H0: np.ndarray, *, relative_sd: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``H0`` with seeded relative noise, and the noise's variance per line.

    Parameters
    ----------
    H0 : complex array
        The noise-free response on the lines (any units).
    relative_sd : float
        ``sd`` of each of the real and imaginary parts of the relative error [1]; the rms of
        ``|H - H0| / |H0|`` is ``sqrt(2) sd``.
    seed : int
        Seed of ``numpy.random.default_rng``: ``e1`` is its first ``H0.size`` normal draws,
        ``e2`` the next.

    Returns
    -------
    H : complex array
        ``H0 (1 + sd (e1 + j e2))``.
    variance : array
        ``2 (sd |H0|)^2``, the expected ``|H - H0|^2`` [units of ``H0`` squared].

    Examples
    --------
    >>> H, v = relative_noise(np.array([2.0 + 0j]), relative_sd=0.0)
    >>> H.tolist(), v.tolist()
    ([(2+0j)], [0.0])
    """
    H0 = np.asarray(H0, complex)
    rng = np.random.default_rng(seed)
    H = H0 * (1 + relative_sd * (rng.standard_normal(H0.size) + 1j * rng.standard_normal(H0.size)))
    return H, (relative_sd * np.abs(H0)) ** 2 * 2


def paper_ga_model(Ka: float, wn: float, xi: float, Ta: float, *, frf: FRFData | None = None) -> FittedModel:
    """``Ga~ = Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))`` as a model file's ``Ga``.

    Parameters
    ----------
    Ka, wn, xi, Ta : float
        [rad/s^2/V, rad/s, 1, s]; ``Ta <= 0`` gives the form without the lag (the parameter is
        kept as given).
    frf : FRFData, optional
        The "measured" lines stored with the model.

    Returns
    -------
    FittedModel
        Parameters without intervals; ``tf`` is :func:`dualdob.gaform.ga_rational`'s.

    Examples
    --------
    >>> m = paper_ga_model(2e-3, 41.5, 0.35, 3.5e-4)
    >>> m.params["wn"].unit, m.tf.den.size
    ('rad/s', 4)
    """
    values = {"Ka": Ka, "wn": wn, "xi": xi, "Ta": Ta}
    params = {k: Param(v, GA_UNITS[k]) for k, v in values.items()}
    return FittedModel(form=GA_FORM, params=params, tf=ga_rational(Ka, wn, xi, Ta if Ta > 0 else 0.0), frf=frf)


def plant_truth(Ga: Rational, Gv: Rational) -> dict[str, Any]:
    """The plant part of a synthetic sweep file's ``/truth``.

    Parameters
    ----------
    Ga : Rational
        The true acceleration object [rad/s^2/V].
    Gv : Rational
        The true velocity object [1].

    Returns
    -------
    dict
        ``Ga_num``, ``Ga_den``, ``Gv_num``, ``Gv_den`` (float arrays) and, when ``Ga`` is of the
        paper's form (:func:`dualdob.gaform.factor_ga` with ``strict=True``), ``Ka, wn, xi, Ta``
        first; a plant of another structure has only its coefficients.

    Examples
    --------
    >>> ga = ga_rational(2e-3, 41.5, 0.35, 3.5e-4)
    >>> t = plant_truth(ga, Rational(np.array([1.0]), np.array([1.0, 1.0])))
    >>> list(t), round(t["wn"], 6)
    (['Ka', 'wn', 'xi', 'Ta', 'Ga_num', 'Ga_den', 'Gv_num', 'Gv_den'], 41.5)
    """
    t: dict[str, Any] = {}
    try:
        t.update(factor_ga(Ga, strict=True).as_dict())
    except ValueError:
        pass                    # a plant of another structure: its coefficients are the truth
    return {**t, "Ga_num": np.asarray(Ga.num, float), "Ga_den": np.asarray(Ga.den, float),
            "Gv_num": np.asarray(Gv.num, float), "Gv_den": np.asarray(Gv.den, float)}
