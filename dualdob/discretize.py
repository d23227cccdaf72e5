r"""Discretisation of the loop controllers and observer filters, as firmware runs them.

Methods (stated per filter in :class:`DiscreteFilter`):

* **Tustin with prewarping** for the compensators and controllers: ``s -> c (z - 1)/(z + 1)``
  with ``c = w0 / tan(w0 T / 2)``, so the discrete response equals the continuous one exactly
  at ``w0`` (``c = 2/T`` without prewarping). Zeros at infinity map to ``z = -1``.
* **Zero-order-hold equivalent** for a plant driven by a held command and read by a sampler
  (``Gp~`` in the position observer, the simulator's mirror, the synthetic sweeps): exact at
  the sampling instants, computed on the state space (:func:`zoh_state_space`: a balanced
  realisation, :func:`dualdob.lti.balanced_ss`, and the matrix exponential of
  ``[[A, B], [0, 0]] T``), and its zeros, poles and gain (:func:`zoh_zpk`, for the
  sections) come from it: the eigenvalues of ``Ad`` and the zeros and gain of
  ``scipy.signal.ss2zpk``. (The invariant zeros as generalised eigenvalues of the Rosenbrock
  pencil were tried: for the velocity object of the reference, a denominator spanning 12
  decades, they are wrong by 20 % in the response; ``ss2zpk`` is right there. Against the
  step-invariant partial fractions the sections agree to 1e-7 at the CCD rates and to 1e-5 at
  0.1 Hz and 5 kHz, where ``ss2zpk``'s numerator polynomial places a zero at 0.99993:
  tests/test_discretize_unchanged.py.)

The ZOH frequency response (:func:`zoh_frequency_response`, ``C (zI - Ad)^{-1} Bd + D`` at
``z = e^{j w T}``, one batched solve) is what the identification fits through the hold
(:mod:`dualdob.sysid.forms`, whose exact Jacobian columns are the same function of the
rational derivatives), plots, validates and merges.

This module is the one discretisation of filters and plants: the exporter, the simulator's
mirror (:mod:`dualdob.sim.plant`), the synthetic sweeps (:mod:`dualdob.sysid.synthetic`) and
the identification call it. The step-invariant partial fractions are its test oracle
(tests/zoh_oracle.py).

The observer filter pairs (DESIGN.md §2) are formed in the discrete domain:

* ``Cfa`` and ``Cfa Ga~`` at the fast rate, Tustin prewarped at the notch frequency
  ``w_fa = sqrt(den[-1]/den[0])`` of Cfa;
* ``Cfp`` (Tustin, prewarped at its pole ``1/T2``) and ``Cfp Gp~`` = Tustin(Cfp) x ZOH(Gp~) at
  the CCD rate, with the common factor ``(z - 1)`` (the zero of Cfp at s = 0 against the
  integrator of Gp~) cancelled exactly, then the model delay ``D~`` as whole frames (a ring
  buffer in firmware).

Filters are kept as second-order sections (scipy order ``b0 b1 b2 a0 a1 a2``), never as one
expanded polynomial. Sections come from ``scipy.signal.zpk2sos(pairing="keep_odd")`` (an odd
order gets one first-order section ``[b0, b1, 0, 1, a1, 0]``), and the overall gain is spread
over the sections (:func:`balance_section_gains`) so that fixed-point exports keep precision.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.signal
from threadpoolctl import ThreadpoolController

from .lti import Rational, balanced_ss
from .platform import Design, Platform

__all__ = [
    "ZOHStateSpace",
    "zoh_state_space",
    "zoh_zpk",
    "zoh_frequency_response",
    "DiscreteFilter",
    "DiscreteDesign",
    "discretize",
    "discretize_zoh",
    "discretize_design",
    "natural_frequency",
    "balance_section_gains",
    "restore_relative_degree",
]


@dataclass(frozen=True)
class DiscreteFilter:
    """A discrete SISO filter as second-order sections plus a whole-sample delay.

    Attributes
    ----------
    name : str
    sos : ndarray, shape (n, 6)
        Sections ``[b0, b1, b2, 1, a1, a2]`` (scipy order). A first-order section has
        ``b2 = a2 = 0``.
    fs_hz : float
        Sampling rate [Hz].
    method : str
        How it was obtained (e.g. ``"tustin, prewarp 40.0 Hz"``).
    delay_samples : int
        Extra pure delay [samples] applied after the sections.
    """

    name: str
    sos: np.ndarray
    fs_hz: float
    method: str
    delay_samples: int = 0
    continuous: Rational | None = field(default=None, compare=False)

    def response(self, f_hz: Any) -> np.ndarray:
        """Frequency response at ``f_hz`` [Hz] (including the delay)."""
        f = np.asarray(f_hz, dtype=float)
        _, h = scipy.signal.sosfreqz(self.sos, worN=f, fs=self.fs_hz)
        return h * np.exp(-2j * np.pi * f / self.fs_hz * self.delay_samples)

    def lfilter(self, x: Any) -> np.ndarray:
        """Filter a signal sampled at ``fs_hz`` (zero initial state), delay included."""
        y = scipy.signal.sosfilt(self.sos, np.asarray(x, dtype=float))
        if self.delay_samples:
            y = np.concatenate([np.zeros(self.delay_samples), y[: y.size - self.delay_samples]])
        return y

    def pole_radius(self) -> float:
        """Largest pole magnitude."""
        p = np.concatenate([np.roots(s[3:]) for s in self.sos]) if len(self.sos) else np.zeros(0)
        return float(np.max(np.abs(p))) if p.size else 0.0


@dataclass(frozen=True)
class DiscreteDesign:
    """Every discrete filter of the loop, at its rate.

    Attributes
    ----------
    Ca, Cv, Cfa, CfaGa : DiscreteFilter
        At the fast rate.
    Cp, Cfp, CfpGp : DiscreteFilter
        At the CCD rate (``CfpGp`` carries the model delay ``D~`` as ``delay_samples``).
    """

    Ca: DiscreteFilter
    Cv: DiscreteFilter
    Cfa: DiscreteFilter
    CfaGa: DiscreteFilter
    Cp: DiscreteFilter
    Cfp: DiscreteFilter
    CfpGp: DiscreteFilter


def natural_frequency(g: Rational) -> float | None:
    """``sqrt(den[-1]/den[0])`` of a second-order denominator [rad/s], else ``None``."""
    d = g.den
    if d.size == 3 and d[0] != 0 and d[-1] / d[0] > 0:
        return float(np.sqrt(d[-1] / d[0]))
    if d.size == 2 and d[0] != 0 and d[-1] / d[0] > 0:
        return float(d[-1] / d[0])
    return None


def balance_section_gains(sos: np.ndarray) -> np.ndarray:
    """Spread the overall gain over the sections so each numerator has the same peak |b|.

    ``zpk2sos`` puts the whole gain in the first section (e.g. 5.8e-4 for ``Cfa Ga~`` at
    5 kHz, only ~10 LSB in q15). Scaling section ``i``'s numerator by ``M / m_i``, with
    ``m_i = max|b_i|`` and ``M`` their geometric mean, keeps the product (the transfer
    function) unchanged and equalises the coefficient precision across sections.
    """
    sos = np.array(sos, dtype=float)
    if sos.shape[0] < 2:
        return sos
    m = np.max(np.abs(sos[:, :3]), axis=1)
    if np.any(m == 0):
        return sos
    target = float(np.exp(np.mean(np.log(m))))
    sos[:, :3] *= (target / m)[:, None]
    return sos


def restore_relative_degree(sos: np.ndarray, r: int) -> np.ndarray:
    """Delay the sections' numerators by ``r`` samples in total.

    ``scipy.signal.zpk2sos`` pads missing zeros *at the origin*, which in the ``z^-1`` form
    of the sections multiplies the filter by ``z^r`` (a strictly proper ZOH model gains a
    direct feedthrough, one sample early). Each padded zero is a trailing ``b2 = 0`` of some
    section; shifting that numerator ``[b0, b1, 0] -> [0, b0, b1]`` multiplies it by ``z^-1``
    and restores the transfer function.
    """
    sos = np.array(sos, dtype=float)
    for i in range(sos.shape[0]):
        while r > 0 and sos[i, 2] == 0.0 and np.any(sos[i, :3] != 0.0):
            sos[i, :3] = [0.0, sos[i, 0], sos[i, 1]]
            r -= 1
    if r > 0:  # not expected; keep the transfer function exact with pure-delay sections
        extra = [[0.0, 0.0, 1.0, 1.0, 0.0, 0.0]] * (r // 2) + [[0.0, 1.0, 0.0, 1.0, 0.0, 0.0]] * (r % 2)
        sos = np.vstack([sos, extra])
    return sos


def _conjugate_pairs(r: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """Roots of a real polynomial with exact conjugate symmetry.

    Root finding splits a double real root by about sqrt(eps) (1e-8) along the real or the
    imaginary axis, depending on the numpy version, and products of discretised factors give
    conjugates that agree only to rounding; scipy 1.11's ``zpk2sos`` then refuses them. Roots
    with ``|imag| <= tol max(1, |r|)`` become real; each root of positive imaginary part is
    paired with its exact conjugate. If the roots are not conjugate-symmetric to begin with
    they are returned unchanged (nothing is dropped).
    """
    r = np.asarray(r, dtype=complex)
    if r.size == 0:
        return r
    small = np.abs(r.imag) <= tol * np.maximum(1.0, np.abs(r))
    upper = r[~small & (r.imag > 0)]
    lower = r[~small & (r.imag < 0)]
    if upper.size != lower.size:
        return r
    return np.concatenate([r[small].real.astype(complex), upper, upper.conj()])


def _zpk_to_filter(z: np.ndarray, p: np.ndarray, k: float, fs: float, name: str, method: str,
                   g: Rational | None, delay: int = 0) -> DiscreteFilter:
    if k == 0.0:
        sos = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    else:
        # 'keep_odd': an odd order gets one first-order section [b0, b1, 0, 1, a1, 0]
        sos = scipy.signal.zpk2sos(_conjugate_pairs(z), _conjugate_pairs(p), k, pairing="keep_odd")
        sos = balance_section_gains(restore_relative_degree(sos, max(0, len(p) - len(z))))
    return DiscreteFilter(name=name, sos=sos, fs_hz=fs, method=method, delay_samples=delay, continuous=g)


def _tustin_zpk(g: Rational, fs: float, prewarp_hz: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    z, p, k = scipy.signal.tf2zpk(g.num, g.den) if not g.is_zero else (np.zeros(0), g.poles(), 0.0)
    fs_eff = fs
    if prewarp_hz is not None:
        w0 = 2 * np.pi * prewarp_hz
        if not 0 < prewarp_hz < fs / 2:
            raise ValueError(f"prewarp frequency {prewarp_hz:g} Hz must lie in (0, {fs / 2:g}) Hz")
        fs_eff = w0 / (2 * np.tan(w0 / (2 * fs)))
    zd, pd, kd = scipy.signal.bilinear_zpk(z, p, k, fs_eff)
    return np.asarray(zd), np.asarray(pd), float(np.real(kd))


def discretize(g: Rational, fs_hz: float, *, prewarp_hz: float | None = None, name: str = "") -> DiscreteFilter:
    """Tustin discretisation of a proper ``g`` at ``fs_hz`` [Hz], prewarped at ``prewarp_hz`` [Hz].

    Raises
    ------
    ValueError
        If ``g`` is improper or the prewarp frequency is not below Nyquist.
    """
    if not g.is_proper:
        raise ValueError(f"{name or 'filter'}: cannot discretise an improper transfer function")
    zd, pd, kd = _tustin_zpk(g, fs_hz, prewarp_hz)
    method = "tustin" + (f", prewarp {prewarp_hz:.6g} Hz" if prewarp_hz else "")
    return _zpk_to_filter(zd, pd, kd, fs_hz, name, method, g)


@dataclass(frozen=True)
class ZOHStateSpace:
    """Exact zero-order-hold discretisation of a proper ``g`` at ``fs_hz``.

    Attributes
    ----------
    A, B, C, D : ndarray
        The continuous balanced realisation (``B`` of shape ``(n, 1)``, ``C`` ``(1, n)``).
    Ad, Bd : ndarray
        ``x_{k+1} = Ad x_k + Bd u_k`` with ``u`` held over one period; ``y_k = C x_k + D u_k``.
    fs_hz : float
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    fs_hz: float


@functools.lru_cache(maxsize=1)
def _blas_controller() -> Any:
    """The BLAS libraries loaded with scipy.linalg (a ``threadpoolctl.ThreadpoolController``).

    ``expm`` of these 2x2 to 8x8 matrices runs on one BLAS thread: a second OpenBLAS thread
    only waits for a core on a busy machine, and a fit calls it many times. The controller is
    built once, since building it inspects every loaded library.
    """

    return ThreadpoolController()


def zoh_state_space(g: Rational, fs_hz: float) -> ZOHStateSpace:
    """Zero-order-hold equivalent of ``g`` at ``fs_hz`` [Hz] on its balanced state space.

    ``expm([[A, B], [0, 0]] T) = [[Ad, Bd], [0, 1]]`` (what ``scipy.signal.cont2discrete(...,
    method="zoh")`` computes, without expanding a polynomial).

    Examples
    --------
    >>> z = zoh_state_space(Rational(np.array([1.0]), np.array([1.0, 0.0])), 10.0)   # 1/s
    >>> float(z.Ad[0, 0]), round(float((z.C @ z.Bd)[0, 0]), 12)
    (1.0, 0.1)
    """
    A, B, C, D = balanced_ss(g)
    n = A.shape[0]
    T = 1.0 / fs_hz
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * T
    M[:n, n:] = B * T
    with _blas_controller().limit(limits=1, user_api="blas"):
        E = scipy.linalg.expm(M)
    return ZOHStateSpace(A=A, B=B, C=C, D=D, Ad=E[:n, :n], Bd=E[:n, n:], fs_hz=float(fs_hz))


def zoh_frequency_response(g: Rational, w_rad_s: Any, fs_hz: float) -> np.ndarray:
    """Response at ``w_rad_s`` [rad/s] of the zero-order-hold equivalent of ``g`` at ``fs_hz`` [Hz].

    ``G_d(z) = C (z I - Ad)^{-1} Bd + D`` at ``z = e^{j w T}`` on :func:`zoh_state_space`,
    one batched linear solve over all frequencies. The resolvent needs no eigenvectors, so it
    holds at repeated poles (a fit passing through ``xi = 1``, or the squared denominators of
    the Jacobians in :mod:`dualdob.sysid.forms`) as anywhere else. This is what a sampled
    sensor sees when the input is held by a DAC: the continuous response plus its aliases,
    about ``G(j w) e^{-j w T/2}`` only when ``G`` rolls off fast above ``fs/2``.

    Parameters
    ----------
    g : Rational
        Proper continuous transfer function.
    w_rad_s : array_like
        Angular frequencies [rad/s].
    fs_hz : float
        Sampling (and hold) rate [Hz].

    Returns
    -------
    ndarray of complex, shape of ``w_rad_s``

    Examples
    --------
    >>> h = zoh_frequency_response(Rational(np.array([1.0]), np.array([1.0, 0.0])), [2 * np.pi], 10.0)  # 1/s
    >>> complex(np.round(h[0], 9))          # T / (e^{j w T} - 1)
    (-0.05-0.153884177j)
    """
    w = np.asarray(w_rad_s, dtype=float)
    ss = zoh_state_space(g, fs_hz)
    d = float(ss.D[0, 0]) if ss.D.size else 0.0
    n = ss.Ad.shape[0]
    if n == 0:
        return np.full(w.shape, d, dtype=complex)
    z = np.exp(1j * w.ravel() / fs_hz)
    M = z[:, None, None] * np.eye(n) - ss.Ad               # (m, n, n): z_k I - Ad
    x = np.linalg.solve(M, np.broadcast_to(ss.Bd.astype(complex), (z.size, n, 1)))
    return (np.einsum("j,kj->k", ss.C[0], x[:, :, 0]) + d).reshape(w.shape)


def zoh_zpk(g: Rational, fs_hz: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles and gain of the ZOH equivalent of ``g`` at ``fs_hz`` (module docstring).

    Examples
    --------
    >>> z, p, k = zoh_zpk(Rational(np.array([1.0]), np.array([1.0, 1.0])), 10.0)   # 1/(s + 1)
    >>> z.size, round(float(p[0].real), 12), round(k, 12)
    (0, 0.904837418036, 0.095162581964)
    """
    ss = zoh_state_space(g, fs_hz)
    if not ss.Ad.size:
        return np.zeros(0, complex), np.zeros(0, complex), float(ss.D[0, 0]) if ss.D.size else 0.0
    with warnings.catch_warnings():
        # a high relative degree makes the numerator's leading coefficients tiny (sampling
        # zeros); they are trimmed, as the warning suggests
        warnings.simplefilter("ignore", scipy.signal.BadCoefficients)
        z, _, k = scipy.signal.ss2zpk(ss.Ad, ss.Bd, ss.C, ss.D)
    z = z[np.isfinite(z)]
    p = np.linalg.eigvals(ss.Ad)          # the poles themselves, not roots of their polynomial
    return _conjugate_pairs(np.asarray(z, complex)), _conjugate_pairs(np.asarray(p, complex)), float(np.real(k))


def discretize_zoh(g: Rational, fs_hz: float, *, name: str = "") -> DiscreteFilter:
    """Zero-order-hold equivalent of ``g`` at ``fs_hz`` [Hz] (exact at the samples)."""
    z, p, k = zoh_zpk(g, fs_hz)
    return _zpk_to_filter(z, p, k, fs_hz, name, "zero-order-hold equivalent (state space)", g)


def _cancel_unit(z: np.ndarray, p: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Cancel pole/zero pairs at z = 1 (an integrator against a differentiating zero)."""
    z, p = list(_conjugate_pairs(z)), list(_conjugate_pairs(p))
    while True:
        zi = [i for i, v in enumerate(z) if abs(v - 1) < tol]
        pi = [i for i, v in enumerate(p) if abs(v - 1) < tol]
        if not zi or not pi:
            return np.array(z, complex), np.array(p, complex)
        z.pop(zi[0])
        p.pop(pi[0])


def discretize_design(platform: Platform, design: Design) -> DiscreteDesign:
    """All discrete filters of ``design`` on ``platform`` (methods: module docstring)."""
    fast, ccd = platform.rates.fast_hz, platform.rates.ccd_hz
    gam = design.Ga_model if design.Ga_model is not None else platform.Ga_model
    gpm = design.Gp_model if design.Gp_model is not None else platform.Gp_model
    if design.model_delay_s is not None:
        mframes = int(round(design.model_delay_s * ccd - 0.5))
    else:
        mframes = platform.model_delay_frames

    def pw(g: Rational, fs: float) -> float | None:
        w = natural_frequency(g)
        if w is None:
            return None
        f = w / (2 * np.pi)
        return f if f < 0.45 * fs else None

    cfa_pw = pw(design.Cfa, fast)
    cfa = discretize(design.Cfa, fast, prewarp_hz=cfa_pw, name="Cfa")
    cfaga = discretize(design.Cfa * gam, fast, prewarp_hz=cfa_pw, name="CfaGa")
    cfp_pw = pw(design.Cfp, ccd)
    cfp = discretize(design.Cfp, ccd, prewarp_hz=cfp_pw, name="Cfp")
    zc, pc, kc = _tustin_zpk(design.Cfp, ccd, cfp_pw)
    zg, pg, kg = zoh_zpk(gpm, ccd)
    z, p = _cancel_unit(np.concatenate([zc, zg]), np.concatenate([pc, pg]))
    cfpgp = _zpk_to_filter(z, p, kc * kg, ccd, "CfpGp",
                           f"tustin(Cfp{', prewarp %.6g Hz' % cfp_pw if cfp_pw else ''}) x zoh(Gp~), "
                           f"(z-1) cancelled, model delay {mframes} frames", design.Cfp * gpm, delay=mframes)
    return DiscreteDesign(
        Ca=discretize(platform.Ca, fast, name="Ca"),
        Cv=discretize(platform.Cv, fast, name="Cv"),
        Cfa=cfa, CfaGa=cfaga,
        Cp=discretize(platform.Cp, ccd, name="Cp"),
        Cfp=cfp, CfpGp=cfpgp,
    )
