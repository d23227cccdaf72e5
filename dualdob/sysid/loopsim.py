"""Closed-loop records with known truth: a plant identified while its own loop is closed.

The loop, all at one rate ``fs`` (plant and controller both zero-order-hold discretised)::

    u = C (r - y_m),   y = G u,   y_m = y + n

``r`` is the reference (the excitation, recorded), ``n`` white sensor noise. With
``G = Bg/Ag`` and ``C = Bc/Ac`` (polynomials in ``z^-1``), ``u = Bc Ag / (Ag Ac + Bg Bc) (r - n)``;
``y`` follows by filtering ``u`` through ``G``. The ZOH discretisation of a strictly proper
``G`` is strictly proper, so the loop has no algebraic loop. The truth of an FRF estimate is the
discrete ``G_d(e^{j w T})`` (:func:`dualdob.sysid.synthetic.discrete_truth`).

H1 on such a record is biased: with the spectra ``S_rr``, ``S_nn`` of ``r`` and ``n``,
``H1 - G = -S_nn/(S_rr + S_nn) (G + 1/C)`` (it tends to ``-1/C`` where the noise dominates),
while ``S_yr/S_ur`` is not (:mod:`dualdob.sysid.closedloop`).

Examples
--------
>>> from dualdob.platform import load_platform
>>> P = load_platform()
>>> e = closed_loop_record(P.Ga, P.Ca, fs_hz=5000.0, duration_s=2.0, noise_sd=0.01, seed=3)
>>> e.reference.shape == e.input.shape == e.output.shape
True
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from dualdob.discretize import discretize_zoh
from dualdob.lti import Rational
from dualdob.sweepfile import EXPERIMENTS, Experiment

from .errors import IdentificationError

__all__ = ["closed_loop_record", "h1_closed_loop_bias"]


def _tf(g: Rational, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` in powers of ``z^-1`` of the ZOH discretisation of ``g`` (leading zeros kept: they
    are the delay that makes the loop causal)."""
    f = discretize_zoh(g, fs_hz)
    b, a = np.ones(1), np.ones(1)
    for sec in f.sos:
        b, a = np.convolve(b, sec[:3]), np.convolve(a, sec[3:])
    return np.concatenate([np.zeros(f.delay_samples), b]), a


def _add(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Sum of two polynomials in ``z^-1`` (aligned at ``z^0``)."""
    out = np.zeros(max(p.size, q.size))
    out[:p.size] += p
    out[:q.size] += q
    return out


def closed_loop_record(g: Rational, c: Rational, *, fs_hz: float = 5000.0, duration_s: float = 20.0,
                       reference_sd: float = 1.0, noise_sd: float = 0.1, f_lo_hz: float = 0.5,
                       f_hi_hz: float = 500.0, seed: int = 0, name: str = "acceleration") -> Experiment:
    """A closed-loop record of plant ``g`` under controller ``c`` (module docstring).

    Parameters
    ----------
    g, c : Rational
        Plant (strictly proper) and controller, continuous; both held and sampled at ``fs_hz``.
    fs_hz : float
        Rate [Hz].
    duration_s : float
        Length [s].
    reference_sd : float
        Standard deviation of the reference, band-limited noise (4th-order Butterworth band
        pass ``f_lo_hz``-``f_hi_hz``) [output units].
    noise_sd : float
        Standard deviation of the white sensor noise on ``y`` [output units].
    seed : int
        Seeds the reference and the noise.
    name : str
        Experiment name.

    Raises
    ------
    IdentificationError
        A closed loop that is unstable.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * fs_hz))
    sos = scipy.signal.butter(4, [f_lo_hz, f_hi_hz], btype="bandpass", fs=fs_hz, output="sos")
    r = scipy.signal.sosfilt(sos, rng.standard_normal(n))
    r = reference_sd * r / np.std(r)
    noise = noise_sd * rng.standard_normal(n)
    bg, ag = _tf(g, fs_hz)
    bc, ac = _tf(c, fs_hz)
    num = np.convolve(bc, ag)
    den = _add(np.convolve(ag, ac), np.convolve(bg, bc))
    if den[0] == 0 or np.max(np.abs(np.roots(den))) >= 1:
        raise IdentificationError("closed loop of the plant and controller is unstable at this rate")
    u = scipy.signal.lfilter(num, den, r - noise)
    y = scipy.signal.lfilter(bg, ag, u) + noise
    _, iu, _, ou = EXPERIMENTS.get(name, ("", "", "", ""))
    return Experiment(name, fs_hz, "noise", input=u, output=y, input_units=iu, output_units=ou, reference=r)


def h1_closed_loop_bias(G: np.ndarray, C: np.ndarray, noise_to_reference: np.ndarray) -> np.ndarray:
    """The limit of H1 on a closed-loop record: ``G - rho (G + 1/C)``, ``rho = S_nn/(S_rr + S_nn)``,
    for ``noise_to_reference = S_nn/S_rr`` per line (module docstring)."""
    q = np.asarray(noise_to_reference, float)
    rho = q / (1 + q)
    return np.asarray(G) - rho * (np.asarray(G) + 1 / np.asarray(C))
