r"""Line-of-sight jitter budget: base motion through the loop plus the sensors' white noise.

The base angle ``theta_d`` reaches the line of sight through the rejection ``E`` of the
structure (``E_dual`` with both observers, ``E_acc`` with ``Cfp = 0``, ``E_0`` for the three
loops; DESIGN.md §2, §9), so with its one-sided PSD ``S_theta_d`` [rad^2/Hz]
(:class:`dualdob.psdfile.DisturbancePSD`, zero outside the file's range)

.. math::

    \sigma_d^2 = \int_{f_{min}}^{f_{max}} |E(j 2\pi f)|^2 \, S_{\theta_d}(f)\, df ,

evaluated by the trapezoidal rule in ``f`` on a log grid of the file's range. The sensors'
white noise adds its parts from :func:`dualdob.loops.noise.noise_budget` (accelerometer,
gyro, CCD; drifts are not in the budget, see that module). The sources are independent, so
their variances add: ``sigma^2 = sigma_d^2 + sum_i sigma_i^2``.

The simulator's check (``dualdob verify --disturbance-psd``, :mod:`dualdob.sim.verify`) draws
the base motion as a random-phase multisine with this spectrum.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dualdob.lti import Rational
from dualdob.platform import Design, Platform
from dualdob.psdfile import DisturbancePSD

from .algebra import LoopBlocks, loop_response
from .noise import SOURCES, noise_budget, noise_grid

__all__ = ["jitter_grid", "CONTRIBUTIONS", "JitterBudget", "disturbance_variance", "jitter_budget"]

#: Keys of :attr:`JitterBudget.parts_rad`, in order.
CONTRIBUTIONS = ("disturbance",) + SOURCES


@dataclass(frozen=True)
class JitterBudget:
    """Predicted line-of-sight RMS and its parts.

    Attributes
    ----------
    label : str
        What was evaluated (``"three loops"``, ``"paper"``, a design name).
    structure : str
        ``"no_dob"``, ``"acc_dob"`` or ``"dual_dob"``.
    parts_rad : dict of str to float
        RMS of each contribution [rad], keys :data:`CONTRIBUTIONS`.
    total_rad : float
        Root of the sum of the parts' variances [rad].
    psd_source : str
    record_s : float
        Record length the noise parts stand for (``f_lo = 1/record_s``) [s].
    """

    label: str
    structure: str
    parts_rad: dict[str, float]
    total_rad: float
    psd_source: str
    record_s: float

    def to_dict(self) -> dict[str, Any]:
        """urad RMS per part: ``{"label", "structure", "total_urad", "parts_urad": {...}, ...}``."""
        return {"label": self.label, "structure": self.structure, "total_urad": self.total_rad * 1e6,
                "parts_urad": {k: v * 1e6 for k, v in self.parts_rad.items()}, "psd": self.psd_source,
                "record_s": self.record_s}


def disturbance_variance(blocks: LoopBlocks, psd: DisturbancePSD, *, structure: str = "dual_dob",
                         n: int = 4000) -> float:
    """``integral |E|^2 S_theta_d df`` over the PSD's range [rad^2] (module docstring).

    Parameters
    ----------
    blocks : LoopBlocks
    psd : DisturbancePSD
    structure : {"dual_dob", "acc_dob", "no_dob"}
        Which rejection: ``E_dual``, ``E_acc`` or ``E_0``.
    n : int
        Log-spaced points over the PSD's range.
    """
    lo, hi = psd.range_hz
    f = np.geomspace(lo, hi, n)
    r = loop_response(blocks, 2 * np.pi * f)
    E = {"dual_dob": r.Edual, "acc_dob": r.Eacc, "no_dob": r.E0}[structure]
    return float(np.trapezoid(np.abs(E) ** 2 * psd.angle_psd(f), f))


def jitter_budget(platform: Platform, design: Design | None, psd: DisturbancePSD, *, structure: str | None = None,
                  label: str | None = None, record_s: float = 10.0, n: int = 4000) -> JitterBudget:
    """Jitter budget of ``design`` on ``platform`` under ``psd``.

    Parameters
    ----------
    platform : Platform
    design : Design or None
        ``None``: the three loops.
    psd : DisturbancePSD
    structure : {"dual_dob", "acc_dob", "no_dob"}, optional
        Default ``"dual_dob"`` (``"no_dob"`` when ``design`` is None). ``"acc_dob"`` evaluates
        ``design`` with ``Cfp = 0`` (the position observer off).
    label : str, optional
    record_s : float
        Record length of the noise parts [s].
    n : int
        Integration points.

    Returns
    -------
    JitterBudget

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.psdfile import DisturbancePSD
    >>> p = load_platform()
    >>> psd = DisturbancePSD(np.array([1.0, 20.0]), np.array([1e-5, 1e-5]), "base_rate")
    >>> b = jitter_budget(p, p.design("paper"), psd)
    >>> sorted(b.parts_rad) == sorted(CONTRIBUTIONS)
    True
    """
    if structure is None:
        structure = "no_dob" if design is None else "dual_dob"
    d = design
    if structure == "acc_dob" and design is not None:
        d = replace(design, Cfp=Rational.constant(0.0))
    if structure == "no_dob":
        d = None
    blocks = LoopBlocks.from_platform(platform, d)
    var_d = disturbance_variance(blocks, psd, structure="no_dob" if d is None else "dual_dob", n=n)
    nb = noise_budget(platform, d, record_s=record_s, n=n)
    parts = {"disturbance": float(np.sqrt(max(var_d, 0.0)))}
    parts.update(nb.by_source_rad)
    total = float(np.sqrt(sum(v ** 2 for v in parts.values())))
    name = label or ("three loops" if design is None else design.name)
    return JitterBudget(name, structure, parts, total, psd.source, float(record_s))


def jitter_grid(platform: Platform, psd: DisturbancePSD, *, record_s: float = 10.0, n: int = 400
                ) -> tuple[np.ndarray, np.ndarray]:
    """The tuner's integration grid of the budget: ``(f [Hz], W)``, ``W`` of shape ``(4, n)``.

    Rows: the base motion (trapezoidal weights times ``S_theta_d``, zero outside the PSD's
    range) and the accelerometer, gyro and CCD white noise
    (:func:`dualdob.loops.noise.noise_grid` on the same points), so that the variance is
    ``sum_k W[0,k] |E_dual|^2 + sum_i sum_k W[i,k] |T_i|^2``. 400 log-spaced points from
    ``1/record_s`` to the fast Nyquist frequency (~100 in a 1-20 Hz spectrum); the reported
    budget (:func:`jitter_budget`, 4000 points per part) is the reference.
    """
    f, W = noise_grid(platform, record_s, n)
    df = np.diff(f)
    tw = np.zeros(f.size)
    tw[:-1] += df / 2
    tw[1:] += df / 2
    return f, np.vstack([tw * psd.angle_psd(f), W])
