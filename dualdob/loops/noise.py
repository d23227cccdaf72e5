r"""Predicted line-of-sight jitter from the sensors' white noise (the price of the observers).

The observers re-inject the sensors they use: ``Cfa`` the accelerometer, ``Cfp`` the CCD
(through ``Cp + Cfp``), so a design that rejects base motion better can amplify noise. The
loop algebra (:mod:`dualdob.loops.algebra`) gives the transfers from the sensor noises to the
line of sight, ``T_a = th/n_a``, ``T_w = th/n_w`` and ``T_c = th/n_th``, and with the
one-sided power spectral densities ``S`` of the noise model the simulator draws
(docs/simulator.md, :func:`dualdob.sim.loop.noise_sequences`)

.. math::

    \sigma_\theta^2 = \int_{f_{lo}}^{f_{hi}} \sum_i |T_i(j 2\pi f)|^2 S_i(f)\,df .

One-sided PSDs of the simulator's white sources (``fs`` fast rate, ``fc`` CCD rate):

* accelerometer white, per-sample std ``N_a sqrt(fs/2)``: ``S = N_a^2`` on ``[0, fs/2]``;
* gyro white (IEEE-952 angle random walk), per-sample std ``N_w sqrt(fs)``: ``S = 2 N_w^2``;
* CCD centroid noise, ``sigma_c`` per frame: ``S = 2 sigma_c^2 / fc`` on ``[0, fc/2]``.

The lower limit stands for the record the RMS is taken over: ``f_lo = 1 / T_record``.
The sensor *drifts* (bias random walks) are left out: started at zero with the run they are
not stationary, and a PSD integral misses their RMS over a record by a factor of 3 to 10
(measured); ``dualdob verify --amplitude 1e-9`` simulates them. Measured against the
noise-only multi-rate simulation (tests/test_noise.py, 4 seeds of 10 s): within 2 % for
every white source with the paper's design; for three loops the gyro term is 10 % low,
because the three loops let the gyro noise wander below ``1/T_record`` (``|T_w|`` rises to
-14 dB at 0.01 Hz) and a 10 s window started from rest sees part of that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualdob.platform import Design, Platform

from .algebra import LoopBlocks, frequency_grid, loop_response

__all__ = ["NoiseBudget", "noise_budget", "noise_grid", "SOURCES"]

#: Noise sources of the budget, in the order of :attr:`NoiseBudget.by_source_rad`.
SOURCES = ("accel white", "gyro white", "ccd")


@dataclass(frozen=True)
class NoiseBudget:
    """Predicted RMS line-of-sight error from the sensors' white noise alone.

    Attributes
    ----------
    rms_rad : float
        Total [rad rms] (root of the sum of the sources' variances; the sources are independent).
    by_source_rad : dict of str to float
        Each source's contribution [rad rms], keys :data:`SOURCES`.
    f_lo_hz, f_hi_hz : float
        Integration band [Hz] (``f_lo = 1/T_record``; ``f_hi`` the fast Nyquist frequency,
        the CCD Nyquist frequency for the CCD term).
    structure : str
        ``"no_dob"`` (three loops) or ``"dual_dob"``.
    """

    rms_rad: float
    by_source_rad: dict[str, float]
    f_lo_hz: float
    f_hi_hz: float
    structure: str

    def to_dict(self) -> dict[str, object]:
        return {"rms_urad": self.rms_rad * 1e6, "by_source_urad": {k: v * 1e6 for k, v in self.by_source_rad.items()},
                "band_hz": [self.f_lo_hz, self.f_hi_hz], "structure": self.structure}


def noise_grid(platform: Platform, record_s: float = 10.0, n: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Integration grid of the budget: ``(f [Hz], W)`` with ``W`` of shape ``(3, n)`` the
    trapezoidal weights times each source's one-sided PSD (rows in :data:`SOURCES` order), so
    that the variance of source ``i`` is ``sum_k W[i, k] |T_i(j 2 pi f_k)|^2``."""
    if not record_s > 0:
        raise ValueError("record_s must be > 0 s")
    nz = platform.noise
    fc = platform.rates.ccd_hz
    f = frequency_grid(1.0 / record_s, platform.rates.nyquist_hz * (1 - 1e-9), n)
    df = np.diff(f)
    tw = np.zeros(n)
    tw[:-1] += df / 2
    tw[1:] += df / 2
    W = np.stack([tw * nz.accel_noise_density ** 2, tw * 2 * nz.gyro_arw ** 2,
                  np.where(f <= fc / 2, tw * 2 * nz.ccd_noise_rms ** 2 / fc, 0.0)])
    return f, W


def noise_budget(platform: Platform, design: Design | None, *, record_s: float = 10.0, n: int = 4000,
                 blocks: LoopBlocks | None = None) -> NoiseBudget:
    """Predicted white-noise line-of-sight RMS of ``platform`` with ``design`` (``None``: three loops).

    Parameters
    ----------
    platform : Platform
        Noise levels (``platform.noise``), rates, controllers and, unless ``blocks`` is
        given, the plant.
    design : Design or None
    record_s : float
        Length of the record the RMS stands for [s]; ``f_lo = 1 / record_s``.
    n : int
        Log-spaced integration points from ``f_lo`` to the fast Nyquist frequency
        (trapezoidal rule in ``f``, :func:`noise_grid`).
    blocks : LoopBlocks, optional
        Blocks to use instead of ``LoopBlocks.from_platform(platform, design)`` (e.g. the
        identified model as the plant).

    Returns
    -------
    NoiseBudget
    """
    f, W = noise_grid(platform, record_s, n)
    b = blocks if blocks is not None else LoopBlocks.from_platform(platform, design)
    r = loop_response(b, 2 * np.pi * f)
    T2 = np.stack([np.abs(x) ** 2 for x in (r.noise_acc, r.noise_gyro, r.noise_ccd)])
    var = np.sum(W * T2, axis=1)
    parts = {k: float(np.sqrt(max(v, 0.0))) for k, v in zip(SOURCES, var)}
    total = float(np.sqrt(sum(v ** 2 for v in parts.values())))
    return NoiseBudget(total, parts, float(f[0]), float(f[-1]), "no_dob" if design is None else "dual_dob")
