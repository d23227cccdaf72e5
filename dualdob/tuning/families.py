r"""Compensator families searched by the tuner (DESIGN.md §6, errata §4).

Each family splits its parameters into *nonlinear* ones ``theta = (f_fa, xi_fa, T2)`` (searched
outside the cone programs) and *linear* ones: the numerator coefficients ``x`` of ``Cfa`` and
``y`` of ``Cfp`` for a fixed denominator. With the denominators fixed,

* ``Cfa(s) = sum_i x_i phi_i(s)`` and ``Cfp(s) = sum_j y_j psi_j(s)``,

so ``1 - Ga~ Cfa`` and ``1 - Gp~ D~ Cfp`` are affine in ``x`` and ``y``.

``paper``
    ``Cfa = Kfa (Ta s + 1) / (s^2 + 2 xi_fa w_fa s + w_fa^2)`` (Eq. 26 with the missing ``s``
    restored; ``Ta`` from the model) and the proper lead-lag ``Cfp = (1 - Kp) s / (T2 s + 1)``,
    i.e. ``Ep^ = 1 - Gp~ Cfp = Kp (T1 s + 1)/(T2 s + 1)`` with ``Kp T1 = T2`` for ``Gp~ = 1/s``
    (the only proper member of the Eq. 40 family). One linear coefficient each:
    ``x = [Kfa / (w_fa^2 c_ref)]``, ``y = [1 - Kp]``.
``fixed-order`` (order ``N >= 2``)
    ``Cfa = b(s) / ((s^2 + 2 xi_fa w_fa s + w_fa^2) (s/p_a + 1)^(N-2))`` with ``b`` any
    polynomial of degree ``N - 1`` (strictly proper), and
    ``Cfp = s c(s) / (T2 s + 1)^M``, ``M = N - 1``, ``c`` of degree ``M - 1``. It contains the
    paper family at the same ``theta`` (``b = Kfa (Ta s + 1)(s/p_a + 1)^(N-2)``,
    ``c = (1 - Kp)(T2 s + 1)^(M-1)``) and allows numerator sign changes (DESIGN.md §4).

Coefficients are scaled so that each linear variable is of order one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dualdob.gaform import factor_ga
from dualdob.lti import Rational

__all__ = ["Theta", "Family", "PaperFamily", "FixedOrderFamily", "make_family", "THETA_BOUNDS", "theta_bounds",
           "ga_form_params"]

#: Search box of the nonlinear parameters: notch frequency [Hz], notch damping [1], lag time constant [s].
#: :func:`theta_bounds` narrows it to the platform's rates.
THETA_BOUNDS = {"f_fa_hz": (1.0, 300.0), "xi_fa": (0.05, 3.0), "T2_s": (5e-4, 0.3)}


def theta_bounds(fast_hz: float, ccd_hz: float) -> dict[str, tuple[float, float]]:
    """Search box for a platform: the lag corner ``1/(2 pi T2)`` at most the CCD Nyquist
    frequency (Cfp runs at the CCD rate; a faster corner would only be an artefact of the
    continuous-time analysis) and the notch at most a tenth of the fast rate."""
    return {"f_fa_hz": (1.0, min(300.0, fast_hz / 10)), "xi_fa": (0.05, 3.0),
            "T2_s": (1.0 / (np.pi * ccd_hz), 0.3)}


@dataclass(frozen=True)
class Theta:
    """Nonlinear parameters: notch frequency ``f_fa_hz`` [Hz], damping ``xi_fa`` [1], lag ``T2_s`` [s]."""

    f_fa_hz: float
    xi_fa: float
    T2_s: float

    @property
    def w_fa(self) -> float:
        """Notch frequency [rad/s]."""
        return 2 * np.pi * self.f_fa_hz

    def clipped(self, bounds: dict[str, tuple[float, float]] | None = None) -> "Theta":
        """This point clipped into ``bounds`` (default :data:`THETA_BOUNDS`)."""
        b = THETA_BOUNDS if bounds is None else bounds
        return Theta(float(np.clip(self.f_fa_hz, *b["f_fa_hz"])), float(np.clip(self.xi_fa, *b["xi_fa"])),
                     float(np.clip(self.T2_s, *b["T2_s"])))

    def to_dict(self) -> dict[str, float]:
        return {"f_fa_hz": self.f_fa_hz, "xi_fa": self.xi_fa, "T2_s": self.T2_s}


#: The tuner reads ``Ka`` off the response at this fraction of ``wn`` (:func:`ga_form_params`).
KA_READ_AT_WN = 1e-3


def ga_form_params(ga: Rational) -> dict[str, float]:
    """``{"Ka": [rad/s^2/V], "wn": [rad/s], "xi": [1], "Ta": [s]}`` of ``Ga~`` in the paper's form,
    as the tuner uses them.

    ``wn``, ``xi`` and ``Ta`` are those of :func:`dualdob.gaform.factor_ga` (``Ta = 0`` when the
    denominator has no real pole besides the resonant pair). ``Ka`` is the in-band gain read off
    the response, ``Re Ga~(j w) / (j w)^2`` at ``w = KA_READ_AT_WN * wn``: it is below the exact
    gain of ``factor_ga`` by about ``(2 xi KA_READ_AT_WN)^2`` relative (5e-7 on the reference
    platform). The robustness set and the lots are centred on this reading, so the tuned designs
    stay those of the benchmark records; centring them on the exact gain moves the default
    tuned ``Cfa`` by 8e-6 relative.

    A ``Ga~`` of another structure (``modes:N``, ``rational``: no double zero at ``s = 0``) is
    read the same way from its poles: ``wn``, ``xi`` of its first resonant pair (the one the notch
    of ``Cfa`` is placed against), ``Ta`` of its slowest real pole; the families only need these
    scales, and every loop quantity uses ``Ga~`` itself.

    Raises
    ------
    ValueError
        If ``Ga~`` has no complex (or double real) resonant pole pair, or an unstable one.
    """
    try:
        f = factor_ga(ga).as_dict()
    except ValueError:
        f = _pole_scales(ga)
    w = KA_READ_AT_WN * f["wn"]
    return {**f, "Ka": float(np.real(ga(1j * w) / (1j * w) ** 2))}


def _pole_scales(ga: Rational) -> dict[str, float]:
    """``wn``, ``xi`` of the first resonant pole pair and ``Ta`` of the slowest real pole of ``ga``."""
    p = ga.poles()
    cplx = sorted((z for z in p if z.imag > 1e-9 * max(1.0, abs(z))), key=abs)
    real = sorted(z.real for z in p if abs(z.imag) <= 1e-9 * max(1.0, abs(z)) and abs(z) > 1e-12)
    if not cplx:
        raise ValueError("Ga~ has no resonant pole pair, which the notch of Cfa is placed against")
    wn = float(abs(cplx[0]))
    xi = float(-cplx[0].real / wn)
    if xi <= 0:
        raise ValueError(f"Ga~'s resonant pole pair is not stable (wn {wn:.4g} rad/s, xi {xi:.3g})")
    return {"wn": wn, "xi": xi, "Ta": float(-1.0 / real[-1]) if real else 0.0}


class Family:
    """A compensator family: nonlinear ``theta``, linear ``x`` (Cfa) and ``y`` (Cfp).

    Attributes
    ----------
    name : str
    nx, ny : int
        Numbers of linear coefficients of Cfa and Cfp.
    """

    name: str = ""
    nx: int = 1
    ny: int = 1

    def __init__(self, ga_model: Rational, coef_bound: float = 20.0) -> None:
        self.ga_model = ga_model
        self.coef_bound = float(coef_bound)
        self.form = ga_form_params(ga_model)
        # |Ga~(j wn)| = Ka wn^2/(2 xi) sets the scale of x: x = 1 makes |Ga~ Cfa(0)| ~ 1 at resonance
        self.c_ref = 1.0 / abs(complex(ga_model(1j * self.form["wn"])))

    # -- numerator bases -------------------------------------------------------------------
    def cfa_den(self, th: Theta) -> np.ndarray:
        raise NotImplementedError

    def cfa_basis(self, th: Theta) -> list[np.ndarray]:
        """Numerator polynomials (descending powers of s) multiplying ``x_i``."""
        raise NotImplementedError

    def cfp_den(self, th: Theta) -> np.ndarray:
        raise NotImplementedError

    def cfp_basis(self, th: Theta) -> list[np.ndarray]:
        raise NotImplementedError

    # -- evaluation ------------------------------------------------------------------------
    def cfa_resp(self, th: Theta, s: np.ndarray) -> np.ndarray:
        """``phi_i(s)``, shape ``(len(s), nx)``."""
        den = np.polyval(self.cfa_den(th), s)
        return np.stack([np.polyval(b, s) / den for b in self.cfa_basis(th)], axis=1)

    def cfp_resp(self, th: Theta, s: np.ndarray) -> np.ndarray:
        """``psi_j(s)``, shape ``(len(s), ny)``."""
        den = np.polyval(self.cfp_den(th), s)
        return np.stack([np.polyval(b, s) / den for b in self.cfp_basis(th)], axis=1)

    def resp_dlog(self, th: Theta, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Derivatives of the bases with respect to ``log theta = (log f_fa, log xi_fa, log T2)``.

        Returns ``(dphi, dpsi)`` of shapes ``(3, len(s), nx)`` and ``(3, len(s), ny)``. This
        default takes central differences; the families below override it with the exact
        derivatives (tested against these differences).
        """
        v = np.log([th.f_fa_hz, th.xi_fa, th.T2_s])
        dphi = np.empty((3, len(s), self.nx), complex)
        dpsi = np.empty((3, len(s), self.ny), complex)
        for i in range(3):
            h = 1e-6
            tp, tm = (Theta(*np.exp(v + sg * h * np.eye(3)[i])) for sg in (1, -1))
            dphi[i] = (self.cfa_resp(tp, s) - self.cfa_resp(tm, s)) / (2 * h)
            dpsi[i] = (self.cfp_resp(tp, s) - self.cfp_resp(tm, s)) / (2 * h)
        return dphi, dpsi

    def cfa(self, th: Theta, x: np.ndarray) -> Rational:
        num = sum(xi * np.asarray(b, float) for xi, b in zip(x, _pad(self.cfa_basis(th))))
        return Rational(np.atleast_1d(num), self.cfa_den(th))

    def cfp(self, th: Theta, y: np.ndarray) -> Rational:
        num = sum(yi * np.asarray(b, float) for yi, b in zip(y, _pad(self.cfp_basis(th))))
        return Rational(np.atleast_1d(num), self.cfp_den(th))

    def x_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box ``|x_i| <= coef_bound`` (``--coef-bound``; keeps every cone program bounded;
        a bound that is reached is reported by ``kkt_report``)."""
        return -self.coef_bound * np.ones(self.nx), self.coef_bound * np.ones(self.nx)

    def y_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return -5.0 * np.ones(self.ny), 5.0 * np.ones(self.ny)

    def physical(self, th: Theta, x: np.ndarray, y: np.ndarray) -> dict[str, Any]:
        """Physical parameters of the design (notch frequency, damping, depth; lead-lag corners)."""
        cfa, cfp = self.cfa(th, x), self.cfp(th, y)
        wn = self.form["wn"]
        da_wfa = abs(1 - complex(self.ga_model(1j * th.w_fa) * cfa(1j * th.w_fa)))
        # Ep^ = 1 - Gp~ Cfp with Gp~ ~ 1/s at low frequency: Ep^(0) = 1 - Cfp'(0)
        eps = 1e-6 / th.T2_s
        ep0 = 1.0 - float(np.real(cfp(1j * eps) / (1j * eps)))
        return {
            "Cfa": {"notch_freq_hz": th.f_fa_hz, "notch_damping": th.xi_fa,
                    "notch_depth_db": float(20 * np.log10(max(da_wfa, 1e-300))),
                    "dc_gain": float(np.real(cfa(1e-9j))),
                    "Ta_s": self.form["Ta"], "model_resonance_hz": wn / (2 * np.pi),
                    "zeros_rad_s": _cplx_list(cfa.zeros()), "poles_rad_s": _cplx_list(cfa.poles())},
            "Cfp": {"lag_time_constant_s": th.T2_s, "lag_corner_hz": 1 / (2 * np.pi * th.T2_s),
                    "low_freq_gain_Kp": ep0,
                    "low_freq_attenuation_db": float(20 * np.log10(max(abs(ep0), 1e-300))),
                    "zeros_rad_s": _cplx_list(cfp.zeros()), "poles_rad_s": _cplx_list(cfp.poles())},
        }


def _cplx_list(z: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in np.asarray(z, complex)]


def _pad(polys: list[np.ndarray]) -> list[np.ndarray]:
    n = max(len(p) for p in polys)
    return [np.concatenate([np.zeros(n - len(p)), p]) for p in polys]


class PaperFamily(Family):
    """The paper's forms (Eqs. 39-40 family); ``x = [Kfa / (w_fa^2 c_ref)]``, ``y = [1 - Kp]``."""

    name = "paper"
    nx = 1
    ny = 1

    def cfa_den(self, th: Theta) -> np.ndarray:
        return np.array([1.0, 2 * th.xi_fa * th.w_fa, th.w_fa ** 2])

    def cfa_basis(self, th: Theta) -> list[np.ndarray]:
        k = th.w_fa ** 2 * self.c_ref
        Ta = self.form["Ta"]
        return [k * np.array([Ta, 1.0])] if Ta > 0 else [np.array([k])]

    def cfp_den(self, th: Theta) -> np.ndarray:
        return np.array([th.T2_s, 1.0])

    def cfp_basis(self, th: Theta) -> list[np.ndarray]:
        return [np.array([1.0, 0.0])]

    def cfa_resp(self, th: Theta, s: np.ndarray) -> np.ndarray:
        w = th.w_fa
        k = w ** 2 * self.c_ref
        Ta = self.form["Ta"]
        num = k * (Ta * s + 1) if Ta > 0 else k * np.ones_like(s)
        return (num / (s * s + 2 * th.xi_fa * w * s + w * w))[:, None]

    def cfp_resp(self, th: Theta, s: np.ndarray) -> np.ndarray:
        return (s / (th.T2_s * s + 1))[:, None]

    def resp_dlog(self, th: Theta, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact: with ``q = s^2 + 2 xi w s + w^2`` and ``phi ~ w^2 / q``,
        ``d phi / d log w = phi (2 - (2 xi w s + 2 w^2) / q)``,
        ``d phi / d log xi = -phi 2 xi w s / q``; ``d psi / d log T2 = -psi T2 s / (T2 s + 1)``."""
        w, xi, T2 = th.w_fa, th.xi_fa, th.T2_s
        q = s * s + 2 * xi * w * s + w * w
        phi, psi = self.cfa_resp(th, s), self.cfp_resp(th, s)
        z = np.zeros_like(phi)
        dphi = np.stack([phi * (2 - (2 * xi * w * s + 2 * w * w) / q)[:, None], -phi * (2 * xi * w * s / q)[:, None],
                         z])
        zp = np.zeros_like(psi)
        dpsi = np.stack([zp, zp, -psi * (T2 * s / (T2 * s + 1))[:, None]])
        return dphi, dpsi

    def x_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(1), self.coef_bound * np.ones(1)   # Kfa >= 0 (positive DC gain, as the paper's)

    def y_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(1), np.ones(1)          # 0 <= Kp <= 1

    def from_paper(self, cfa: Rational, cfp: Rational) -> tuple[Theta, np.ndarray, np.ndarray]:
        """``(theta, x, y)`` of a design in this family's form (e.g. the paper's Eqs. 39-40)."""
        den = cfa.den / cfa.den[0]
        w = float(np.sqrt(den[2]))
        xi = float(den[1] / (2 * w))
        kfa = float(cfa.num[-1] / cfa.den[0])
        T2 = float(cfp.den[0] / cfp.den[-1])
        c = float(cfp.num[0] / cfp.den[-1])
        th = Theta(w / (2 * np.pi), xi, T2)
        return th, np.array([kfa / (w ** 2 * self.c_ref)]), np.array([c])


class FixedOrderFamily(Family):
    """Fixed denominators, free numerators of order ``N`` (see module docstring)."""

    name = "fixed-order"

    def __init__(self, ga_model: Rational, order: int = 3, extra_pole_hz: float = 250.0,
                 coef_bound: float = 20.0) -> None:
        if order < 2:
            raise ValueError("fixed-order family needs {order} >= 2")
        super().__init__(ga_model, coef_bound)
        self.order = int(order)
        self.nx = self.order
        self.ny = self.order - 1
        self.pa = 2 * np.pi * extra_pole_hz

    def cfa_den(self, th: Theta) -> np.ndarray:
        d = np.array([1.0, 2 * th.xi_fa * th.w_fa, th.w_fa ** 2])
        for _ in range(self.order - 2):
            d = np.polymul(d, [1.0 / self.pa, 1.0])
        return d

    def w_scale(self, th: Theta) -> float:
        """Scale frequency of the numerator basis, ``sqrt(w_fa wn)`` [rad/s] (``wn`` the model's
        resonance): ``phi_i = c_ref w_s^2 (s/w_s)^i / den``. Scaling by ``w_fa`` alone made
        the coefficient of a low notch huge (``x_0 = 57`` at 1 Hz, on the box of 20); by ``wn``
        alone, that of the paper's 37 Hz notch (``x_0 = 45``). The geometric mean keeps both
        below 10."""
        return float(np.sqrt(th.w_fa * self.form["wn"]))

    def cfa_resp(self, th: Theta, s: np.ndarray) -> np.ndarray:
        # direct evaluation (same as the polynomial form, without polyval overhead)
        w = th.w_fa
        ws = self.w_scale(th)
        den = (s * s + 2 * th.xi_fa * w * s + w * w) * (s / self.pa + 1) ** (self.order - 2)
        k = ws ** 2 * self.c_ref
        return (k / den)[:, None] * (s[:, None] / ws) ** np.arange(self.nx)[None, :]

    def cfp_resp(self, th: Theta, s: np.ndarray) -> np.ndarray:
        T2 = th.T2_s
        den = (T2 * s + 1) ** self.ny
        return (s / den)[:, None] * (T2 * s[:, None]) ** np.arange(self.ny)[None, :]

    def resp_dlog(self, th: Theta, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact: ``phi_i ~ w_s^(2-i) s^i / (q (s/p_a + 1)^(N-2))`` with ``w_s^2 = w wn`` and
        ``q = s^2 + 2 xi w s + w^2``, and ``psi_j = s (T2 s)^j / (T2 s + 1)^M``, so
        ``d phi_i / d log w = phi_i (1 - i/2 - (2 xi w s + 2 w^2) / q)``,
        ``d phi_i / d log xi = -phi_i 2 xi w s / q`` and
        ``d psi_j / d log T2 = psi_j (j - M T2 s / (T2 s + 1))``."""
        w, xi, T2 = th.w_fa, th.xi_fa, th.T2_s
        q = s * s + 2 * xi * w * s + w * w
        phi, psi = self.cfa_resp(th, s), self.cfp_resp(th, s)
        i = np.arange(self.nx)[None, :]
        j = np.arange(self.ny)[None, :]
        dphi = np.stack([phi * (1 - i / 2 - ((2 * xi * w * s + 2 * w * w) / q)[:, None]),
                         -phi * (2 * xi * w * s / q)[:, None], np.zeros_like(phi)])
        zp = np.zeros_like(psi)
        dpsi = np.stack([zp, zp, psi * (j - (self.ny * T2 * s / (T2 * s + 1))[:, None])])
        return dphi, dpsi

    def cfa_basis(self, th: Theta) -> list[np.ndarray]:
        ws = self.w_scale(th)
        k = ws ** 2 * self.c_ref
        out = []
        for i in range(self.nx):
            p = np.zeros(i + 1)
            p[0] = k / ws ** i
            out.append(p)
        return out

    def cfp_den(self, th: Theta) -> np.ndarray:
        d = np.array([1.0])
        for _ in range(self.ny):
            d = np.polymul(d, [th.T2_s, 1.0])
        return d

    def cfp_basis(self, th: Theta) -> list[np.ndarray]:
        out = []
        for j in range(self.ny):
            p = np.zeros(j + 2)
            p[0] = th.T2_s ** j
            out.append(p)
        return out

    def raised(self) -> "FixedOrderFamily":
        """The family of order ``N + 1`` (same extra pole); it contains this one (:meth:`raise_order`)."""
        return FixedOrderFamily(self.ga_model, self.order + 1, extra_pole_hz=self.pa / (2 * np.pi),
                                coef_bound=self.coef_bound)

    def raise_order(self, th: Theta, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of the same design in :meth:`raised` (exact containment).

        Numerator and denominator of ``Cfa`` gain the factor ``(s/p_a + 1)``, those of ``Cfp``
        the factor ``(T2 s + 1)``: with ``phi_i ~ (s/w_s)^i`` and ``psi_j ~ (T2 s)^j`` this is
        ``x'_i = x_i + (w_s/p_a) x_{i-1}`` and ``y'_j = y_j + y_{j-1}``.
        """
        xr = np.concatenate([x, [0.0]]) + self.w_scale(th) / self.pa * np.concatenate([[0.0], x])
        yr = np.concatenate([y, [0.0]]) + np.concatenate([[0.0], y])
        return xr, yr

    def from_paper_coeffs(self, th: Theta, x_paper: np.ndarray, y_paper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Embed a paper-family point at the same ``theta`` (exact containment)."""
        Ta = self.form["Ta"]
        num = x_paper[0] * th.w_fa ** 2 * self.c_ref * (np.array([Ta, 1.0]) if Ta > 0 else np.array([1.0]))
        for _ in range(self.order - 2):
            num = np.polymul(num, [1.0 / self.pa, 1.0])
        num = np.concatenate([np.zeros(self.nx - len(num)), num])[-self.nx:]
        ws = self.w_scale(th)
        k = ws ** 2 * self.c_ref
        x = np.array([num[self.nx - 1 - i] / (k / ws ** i) for i in range(self.nx)])
        c = y_paper[0] * np.array([1.0])
        for _ in range(self.ny - 1):
            c = np.polymul(c, [th.T2_s, 1.0])
        c = np.concatenate([np.zeros(self.ny - len(c)), c])
        y = np.array([c[self.ny - 1 - j] / th.T2_s ** j for j in range(self.ny)])
        return x, y


def make_family(name: str, ga_model: Rational, order: int | None = None, coef_bound: float = 20.0) -> Family:
    """``"paper"`` or ``"fixed-order"`` (``order`` default 3), linear coefficients in ``+-coef_bound``."""
    if name == "paper":
        return PaperFamily(ga_model, coef_bound)
    if name == "fixed-order":
        return FixedOrderFamily(ga_model, 3 if order is None else order, coef_bound=coef_bound)
    raise ValueError(f"unknown family {name!r}; choose paper or fixed-order")
