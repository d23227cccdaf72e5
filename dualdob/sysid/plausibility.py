"""Refuse a fit that cannot describe the object it claims to be, with the likely cause.

A fit is implausible when a physical parameter leaves its domain: a time constant (``Ta``, ``T1``, ``T2``) or a natural
  frequency (``wn``, ``wv``) whose 95 % interval reaches below zero, a damping (``xi``, ``xv``)
  below zero, or a two-sided damping interval reaching below zero. Parameters already fixed or
  bounded one-sidedly by the fit (they carry a ``note`` that says why) are not counted again.

(How well a fit describes its data is judged by :mod:`dualdob.sysid.acceptance`, on figures that do
not scale with the noise; ``chi2/dof`` is no criterion.) Such a fit almost always means the data
are not what the options say: the other experiment
(``--experiment``), swapped or wrong columns (``--input-col``/``--output-col``), or other units
(mV, deg/s, g). :func:`implausibility` lists the reasons; the caller refuses or, with ``--force``,
writes the model with them as warnings.
"""

from __future__ import annotations

from dualdob.errors import Worded
from dualdob.modelfile import FittedModel

__all__ = ["implausibility", "LIKELY_CAUSE"]

_POSITIVE = ("Ta", "T1", "T2", "wn", "wv")
_DAMPING = ("xi", "xv")
#: The data that are not what the options say, naming identify's options (a worded text: it is
#: also read from model.json under other commands, hence the command in each field).
LIKELY_CAUSE = Worded("likely cause: data of the other experiment ({identify.experiment}), wrong or swapped columns "
                      "({identify.input_col}/{identify.output_col}, {identify.record}, {identify.var}) or other units "
                      "(mV, deg/s, g)")


def implausibility(name: str, m: FittedModel, experiment: str) -> list[str]:
    """Reasons why the fit ``m`` of ``name`` (``"Ga"``/``"Gp"``) is not a plausible ``experiment`` object.

    Parameters
    ----------
    name : str
        ``"Ga"`` or ``"Gp"``.
    m : FittedModel
    experiment : str
        The experiment the data were said to be (for the message).

    Returns
    -------
    list of str
        Empty when plausible.

    Examples
    --------
    >>> import numpy as np
    >>> from dualdob.lti import Rational
    >>> from dualdob.modelfile import Param
    >>> m = FittedModel("f", {"T1": Param(1e-3, "s", (-1e-3, 3e-3))}, Rational(np.ones(1), np.ones(1)))
    >>> [r.split(":")[0] for r in implausibility("Gp", m, "velocity")]
    ['Gp fit']
    """
    out: list[str] = []
    for k, p in m.params.items():
        if p.note:
            continue
        lo = None if p.ci95 is None else p.ci95[0]
        reach = "" if lo is None else f" with a 95 % interval reaching {lo:.3g} {p.unit}"
        if k in _POSITIVE and (p.value <= 0 or (lo is not None and lo < 0)):
            out.append(f"{name} fit: {k} = {p.value:.3g} {p.unit}{reach}: a "
                       f"{'time constant' if p.unit == 's' else 'natural frequency'} must be positive")
        elif k in _DAMPING and (p.value < 0 or (lo is not None and lo < 0)):
            out.append(f"{name} fit: damping {k} = {p.value:.3g}{reach}: a damping must be positive")
    return out
