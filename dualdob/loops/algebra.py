r"""Exact frequency responses of the three-loop and dual-DOB structures (DESIGN.md §2).

Signals (rad, rad/s, rad/s^2, V): plant ``a_p = Ga u``; the base disturbance enters as an
inertial output disturbance, ``th = Ga u / s^2 + th_d``. Sensors: accelerometer
``a_m = s^2 th + n_a``, gyro ``w_m = s th + n_w``, CCD ``th_m = D th + n_th`` with
``D = exp(-s tau)``. Position loop ``v = Cp (th_ref - th_m) - Cfp d_p`` with
``d_p = th_m - Gp~ D~ v``; velocity loop ``r_a = Cv (v - w_m)``; acceleration loop
``u = Ca (r_a - a_m) - Cfa d_a`` with ``d_a = a_m - Ga~ u``.

Derivation (eliminate signals, ``th_ref`` and the noises zero unless named):

* position loop: ``v (1 - Cfp Gp~ D~) = Cp th_ref - (Cp + Cfp) th_m``, i.e.
  ``v Dp = Cp th_ref - (Cp + Cfp) D th`` with ``Dp = 1 - Gp~ D~ Cfp``;
* acceleration loop: ``u (1 - Cfa Ga~) = Ca Cv (v - s th) - (Ca + Cfa) s^2 th``,
  with ``Da = 1 - Ga~ Cfa``;
* plant: ``s^2 (th - th_d) = Ga u``. Substituting ``u`` and ``v`` and multiplying by
  ``Dp Ga / s^2``,

.. math::

    th \, [A D_p + (C_p + C_{fp}) D B] = D_a D_p \, th_d + C_p B \, th_{ref} + \dots

with ``A = 1 + Ga Ca + (Ga - Ga~) Cfa + Ga Ca Cv / s`` and ``B = Ga Ca Cv / s^2``. Hence

* ``E_dual = Da Dp / Den``, ``Den = A Dp + (Cp + Cfp) D B``;
* ``T = Cp B / Den`` (tracking);
* ``E_acc = Da / (A + Cp D B)`` (``Cfp = 0``); ``E_0 = 1 / (A0 + Cp D B)`` with
  ``A0 = A(Cfa = 0)`` (three loops, the exact form of the paper's Eq. 2);
* noise to line of sight: ``th/n_a = -Ga (Ca + Cfa) Dp / (s^2 Den)``,
  ``th/n_w = -B Dp / Den``, ``th/n_th = -(Cp + Cfp) B / Den``.

Small-gain ratios (frequency-wise, the honest form of the paper's Lemma 1):
``Den = P0 + Cfp (D B - Gp~ D~ A)`` with ``P0 = A + Cp D B``, so with ``P0`` stable the
loop stays stable if ``|Cfp| |D B - Gp~ D~ A| / |P0| < 1`` at every frequency. Likewise
``P0 = P3 + (Ga - Ga~) Cfa`` with ``P3 = A0 + Cp D B`` the three-loop characteristic
function, giving ``|(Ga - Ga~) Cfa| / |P3| < 1`` for the acceleration observer.

When ``D = D~ = 1`` these reduce to the paper's Eq. 3.

The kernel
----------
Every other module gets these quantities from here. :class:`Grid` holds the blocks that do
not depend on the compensators at a set of frequencies (:func:`frequency_grid`, the one grid
factory); :func:`loop_terms` adds the compensator responses ``Cfa(jw)``, ``Cfp(jw)`` (shape
``(K,)`` or ``(K, m)`` for ``m`` candidates at once) and returns :class:`LoopTerms`;
:meth:`LoopTerms.grad` returns the derivatives of the same quantities for given
derivatives of ``Cfa`` and ``Cfp`` (one column per variable), by the chain rule

* ``dA = (Ga - Ga~) dCfa``, ``dDa = -Ga~ dCfa``, ``dDp = -Gp~ D~ dCfp``,
* ``dDen = dA Dp + A dDp + D B dCfp``, ``dP0 = dA``, ``dQ = -Gp~ D~ dA``.

With ``Cfp`` held, ``Da``, ``A``, ``Num = Da Dp``, ``Den``, ``P0`` are affine in the
numerator coefficients of ``Cfa`` (and likewise with ``Cfa`` held), so the value and the
derivative at a point are the exact affine form ``q(z) = q(z_p) + dq (z - z_p)`` that the
cone programs need (:meth:`LoopTerms.affine`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from dualdob.lti import Rational, pade_delay
from dualdob.platform import Design, Platform

__all__ = ["LoopBlocks", "LoopResponse", "loop_response", "hz_to_rad", "pade_rational", "frequency_grid", "in_band",
           "IN_BAND_RTOL", "Grid", "LoopTerms", "LoopGrad", "loop_terms", "QUANTITIES"]

#: Relative tolerance of the band edges in :func:`in_band` (a grid point computed as the band
#: edge itself must count as in band whatever the rounding of ``logspace``).
IN_BAND_RTOL = 1e-12


def hz_to_rad(f_hz: Any) -> np.ndarray:
    """Convert frequencies [Hz] to angular frequencies [rad/s].

    Examples
    --------
    >>> float(hz_to_rad(1.0)[()])
    6.283185307179586
    """
    return 2.0 * np.pi * np.asarray(f_hz, dtype=float)


def frequency_grid(lo_hz: float, hi_hz: float, n: int) -> np.ndarray:
    """``n`` log-spaced frequencies from ``lo_hz`` to ``hi_hz`` [Hz], both included: the grid
    factory of every frequency-wise computation of the tuner.

    Examples
    --------
    >>> frequency_grid(1.0, 100.0, 3).tolist()
    [1.0, 10.0, 100.0]
    """
    return np.logspace(np.log10(lo_hz), np.log10(hi_hz), int(n))


def in_band(f_hz: Any, band_hz: tuple[float, float]) -> np.ndarray:
    """Mask of the frequencies [Hz] inside ``band_hz`` (edges included, :data:`IN_BAND_RTOL`).

    Examples
    --------
    >>> in_band([0.5, 1.0, 20.0, 21.0], (1.0, 20.0)).tolist()
    [False, True, True, False]
    """
    f = np.asarray(f_hz, float)
    lo, hi = band_hz
    return (f >= lo * (1 - IN_BAND_RTOL)) & (f <= hi * (1 + IN_BAND_RTOL))


def pade_rational(delay_s: float, order: int) -> Rational:
    """Padé approximant of ``exp(-s delay_s)`` as a :class:`Rational` (1 when no delay).

    Examples
    --------
    >>> g = pade_rational(1e-3, 4)
    >>> bool(abs(g(1j * 100.0) - np.exp(-1j * 0.1)) < 1e-12)
    True
    """
    return pade_delay(delay_s, order)


@dataclass(frozen=True)
class LoopBlocks:
    """Every block of the dual-DOB structure, the exact inputs of the loop algebra.

    Attributes
    ----------
    Ga : Rational
        True acceleration object [rad/s^2 per V].
    Ga_model, Gp_model : Rational
        Observer models ``Ga~`` and ``Gp~``.
    Ca, Cv, Cp : Rational
        Loop controllers.
    Cfa, Cfp : Rational
        Disturbance compensators (zero for the three-loop structure).
    delay_s : float
        True CCD delay ``tau`` of ``D = exp(-s tau)`` [s].
    model_delay_s : float
        Observer model delay of ``D~`` [s].
    plant_delay_s : float
        Delay of the fast loop's command hold, applied to the true plant only:
        the loop sees ``Ga exp(-s plant_delay_s)`` [s]. Half a fast sample for a
        zero-order hold; 0 for the ideal continuous loop.
    Ga_delay_s : float
        Dead time of the true plant itself [s] (``Platform.Ga_delay_s``, the fitted delay of an
        identified ``Ga~``), in series with the hold: the loop sees
        ``Ga exp(-s plant_dead_time_s)``; the observer model ``Ga_model`` does not carry it.
    """

    Ga: Rational
    Ga_model: Rational
    Gp_model: Rational
    Ca: Rational
    Cv: Rational
    Cp: Rational
    Cfa: Rational
    Cfp: Rational
    delay_s: float
    model_delay_s: float
    plant_delay_s: float = 0.0
    Ga_delay_s: float = 0.0

    @property
    def plant_dead_time_s(self) -> float:
        """``plant_delay_s + Ga_delay_s``: the whole dead time between the command and the true plant [s]."""
        return self.plant_delay_s + self.Ga_delay_s

    @classmethod
    def from_platform(cls, platform: Platform, design: Design | None = None) -> "LoopBlocks":
        """Blocks of ``platform`` with ``design`` (the three-loop structure when ``None``).

        A design carrying its own models (``Design.Ga_model`` etc.) overrides the
        platform's observer models.

        Examples
        --------
        >>> from dualdob.platform import load_platform
        >>> b = LoopBlocks.from_platform(load_platform())
        >>> b.Cfa.is_zero, b.plant_delay_s
        (True, 0.0001)
        """
        zero = Rational.constant(0.0)
        if design is None:
            cfa, cfp, gam, gpm, md = zero, zero, None, None, None
        else:
            cfa, cfp, gam, gpm, md = design.Cfa, design.Cfp, design.Ga_model, design.Gp_model, design.model_delay_s
        return cls(
            Ga=platform.Ga,
            Ga_model=gam if gam is not None else platform.Ga_model,
            Gp_model=gpm if gpm is not None else platform.Gp_model,
            Ca=platform.Ca, Cv=platform.Cv, Cp=platform.Cp,
            Cfa=cfa, Cfp=cfp,
            delay_s=platform.delay_s,
            model_delay_s=md if md is not None else platform.model_delay_s,
            plant_delay_s=platform.hold_delay_s,
            Ga_delay_s=platform.Ga_delay_s,
        )

    def with_(self, **changes: Any) -> "LoopBlocks":
        """A copy with some blocks replaced."""
        return replace(self, **changes)

    def blocks_dict(self) -> dict[str, dict[str, list[float]]]:
        """``{"Ga": {"num":..., "den":...}, ...}`` (the ``blocks`` of ``analyze --json``)."""
        names = ["Ga", "Ga_model", "Gp_model", "Ca", "Cv", "Cp", "Cfa", "Cfp"]
        return {n: getattr(self, n).to_dict() for n in names}


@dataclass(frozen=True)
class Grid:
    """The compensator-free blocks at angular frequencies ``w`` [rad/s] (all arrays ``(K,)``).

    ``Ga`` includes the hold delay (or is measured data); ``GpmDm = Gp~ D~``; ``DB = D B``;
    ``A0 = 1 + Ga Ca + Ga Ca Cv / s`` and ``P3 = A0 + Cp D B`` (three loops).
    """

    w: np.ndarray
    Ga: np.ndarray
    Gam: np.ndarray
    Gpm: np.ndarray
    Dm: np.ndarray
    Ca: np.ndarray
    Cv: np.ndarray
    Cp: np.ndarray
    D: np.ndarray
    A0: np.ndarray
    B: np.ndarray
    P3: np.ndarray

    @classmethod
    def build(cls, blocks: LoopBlocks, w: Any, Ga_frf: np.ndarray | None = None,
              pade_order: int | None = None) -> "Grid":
        """The blocks of ``blocks`` at ``w`` [rad/s] (> 0); ``Ga_frf`` replaces ``Ga`` (and its
        hold delay) by data; ``pade_order`` replaces each exact delay by its Padé approximant.

        Examples
        --------
        >>> from dualdob.platform import load_platform
        >>> g = Grid.build(LoopBlocks.from_platform(load_platform()), hz_to_rad([1.0, 10.0]))
        >>> g.P3.shape
        (2,)
        """
        w = np.atleast_1d(np.asarray(w, dtype=float))
        if np.any(w <= 0) or not np.all(np.isfinite(w)):
            raise ValueError("frequencies must be finite and > 0 rad/s")
        s = 1j * w
        if pade_order is None:
            def delay(tau: float) -> np.ndarray:
                return np.exp(-s * tau)
        else:
            def delay(tau: float) -> np.ndarray:
                return pade_rational(tau, pade_order)(s)
        if Ga_frf is None:
            Ga = blocks.Ga(s) * delay(blocks.plant_dead_time_s)
        else:
            Ga = np.asarray(Ga_frf, dtype=complex)
            if Ga.shape != w.shape:
                raise ValueError(f"Ga_frf has shape {Ga.shape} but w has shape {w.shape}")
        return cls._assemble(w, Ga, Gam=blocks.Ga_model(s), Gpm=blocks.Gp_model(s), Dm=delay(blocks.model_delay_s),
                             Ca=blocks.Ca(s), Cv=blocks.Cv(s), Cp=blocks.Cp(s), D=delay(blocks.delay_s))

    @classmethod
    def _assemble(cls, w: np.ndarray, Ga: np.ndarray, **fixed: np.ndarray) -> "Grid":
        """The grid of the plant ``Ga`` and the plant-free blocks ``fixed`` (Gam, Gpm, Dm, Ca,
        Cv, Cp, D) at ``w``: the three-loop terms ``A0``, ``B``, ``P3`` from them."""
        s = 1j * w
        GaCa = Ga * fixed["Ca"]
        A0 = 1.0 + GaCa + GaCa * fixed["Cv"] / s
        B = GaCa * fixed["Cv"] / s ** 2
        return cls(w=w, Ga=Ga, A0=A0, B=B, P3=A0 + fixed["Cp"] * fixed["D"] * B, **fixed)

    def with_plants(self, Ga: np.ndarray) -> "Grid":
        """The grid at these points once per row of ``Ga`` (shape ``(m, K)``), with that row's
        plant in place of ``Ga``, plant after plant (``m K`` points): the blocks that do not
        depend on the plant are not evaluated again."""
        Ga = np.atleast_2d(np.asarray(Ga, complex))
        m, K = Ga.shape
        if K != len(self.w):
            raise ValueError(f"Ga has {K} columns but the grid has {len(self.w)} points")
        idx = np.tile(np.arange(K), m)
        fixed = {k: getattr(self, k)[idx] for k in ("Gam", "Gpm", "Dm", "Ca", "Cv", "Cp", "D")}
        return Grid._assemble(self.w[idx], Ga.ravel(), **fixed)

    @property
    def f_hz(self) -> np.ndarray:
        """Frequencies [Hz]."""
        return self.w / (2 * np.pi)

    @cached_property
    def s(self) -> np.ndarray:
        """``j w`` [rad/s]."""
        return 1j * self.w

    def take(self, idx: Any) -> "Grid":
        """The grid at the points ``idx``."""
        return Grid(**{k: getattr(self, k)[idx] for k in self.__dataclass_fields__})

    @staticmethod
    def concat(grids: list["Grid"]) -> "Grid":
        """One grid of all points of ``grids``, in order."""
        return Grid(**{k: np.concatenate([getattr(g, k) for g in grids]) for k in Grid.__dataclass_fields__})


#: Loop quantities of :class:`LoopTerms` and :class:`LoopGrad`, by name (what a goal's rows
#: name as their numerator and denominator, :mod:`dualdob.tuning.goals`).
QUANTITIES = ("Cfa", "Cfp", "Da", "Dp", "A", "Den", "Num", "P0", "P3", "Q", "sg_p", "sg_a", "one",
              "noise_acc", "noise_gyro", "noise_ccd", "dm_u", "dm_r_a", "dm_v", "sg_p0")


def _col(a: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``a`` (K,) shaped to broadcast against ``like`` ((K,) or (K, m))."""
    return a if like.ndim == 1 else a.reshape(a.shape + (1,) * (like.ndim - 1))


@dataclass(frozen=True)
class LoopTerms:
    """Loop quantities of compensator responses ``Cfa``, ``Cfp`` on a :class:`Grid`.

    Shapes follow ``Cfa``/``Cfp``: ``(K,)`` for one design, ``(K, m)`` for ``m`` at once.
    Names follow DESIGN.md §2; ``Num = Da Dp`` (so ``E_dual = Num / Den``), ``Q = D B - Gp~ D~ A``,
    ``sg_p = Cfp Q`` and ``sg_a = (Ga - Ga~) Cfa`` are the numerators of the small-gain ratios
    (over ``P0`` and ``P3``), ``noise_*`` the numerators of the noise transfers over ``Den``.
    """

    grid: Grid
    Cfa: np.ndarray
    Cfp: np.ndarray
    Da: np.ndarray
    Dp: np.ndarray
    A: np.ndarray
    Den: np.ndarray
    P0: np.ndarray

    def _c(self, a: np.ndarray) -> np.ndarray:
        return _col(a, self.Den)

    @cached_property
    def Num(self) -> np.ndarray:
        return self.Da * self.Dp

    @cached_property
    def P3(self) -> np.ndarray:
        return self._c(self.grid.P3) * np.ones_like(self.Den)

    @cached_property
    def one(self) -> np.ndarray:
        return np.ones_like(self.Den)

    @cached_property
    def Q(self) -> np.ndarray:
        g = self.grid
        return self._c(g.D * g.B) - self._c(g.Gpm * g.Dm) * self.A

    @cached_property
    def sg_p(self) -> np.ndarray:
        return self.Cfp * self.Q

    @cached_property
    def sg_a(self) -> np.ndarray:
        g = self.grid
        return self._c(g.Ga - g.Gam) * self.Cfa

    @cached_property
    def noise_acc(self) -> np.ndarray:
        g = self.grid
        return -self._c(g.Ga / g.s ** 2) * (self._c(g.Ca) + self.Cfa) * self.Dp

    @cached_property
    def noise_gyro(self) -> np.ndarray:
        return -self._c(self.grid.B) * self.Dp

    @cached_property
    def noise_ccd(self) -> np.ndarray:
        return -(self._c(self.grid.Cp) + self.Cfp) * self._c(self.grid.B)

    # Disk margins (loops.diskmargin): S - 1/2 = dm_p / Den at the break points u, r_a, v,
    # with S_u = Da Dp / Den, S_r_a = A1 Dp / Den (A1 = A - s B), S_v = A Dp / Den.
    @cached_property
    def dm_u(self) -> np.ndarray:
        return self.Num - 0.5 * self.Den

    @cached_property
    def dm_r_a(self) -> np.ndarray:
        g = self.grid
        return (self.A - self._c(g.s * g.B)) * self.Dp - 0.5 * self.Den

    @cached_property
    def dm_v(self) -> np.ndarray:
        return self.A * self.Dp - 0.5 * self.Den

    @cached_property
    def sg_p0(self) -> np.ndarray:
        """``Cfp (D B - Gp~ D~ A0)``: the small-gain numerator of the position observer with
        ``Cfa = 0`` (the acceleration observer off), over ``P3``."""
        g = self.grid
        return self.Cfp * self._c(g.D * g.B - g.Gpm * g.Dm * g.A0)

    @cached_property
    def Edual(self) -> np.ndarray:
        return self.Num / self.Den

    @cached_property
    def improvement_db(self) -> np.ndarray:
        """``20 log10 |E_dual / E_0|`` [dB]."""
        with np.errstate(divide="ignore"):
            return 20 * np.log10(np.abs(self.Num) * self._c(np.abs(self.grid.P3)) / np.abs(self.Den))

    def get(self, name: str) -> np.ndarray:
        """The quantity ``name`` (one of :data:`QUANTITIES`)."""
        return getattr(self, name)

    def grad(self, dCfa: np.ndarray, dCfp: np.ndarray) -> "LoopGrad":
        """Derivatives of every quantity for ``dCfa``, ``dCfp`` of shape ``(K, n)`` (one column
        per variable; this design only, ``Cfa`` of shape ``(K,)``)."""
        return LoopGrad(self, np.asarray(dCfa), np.asarray(dCfp))

    def affine(self, name: str, d: "LoopGrad", zp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q0, Q)`` with ``q(z) = q0 + Q z`` the first-order form of quantity ``name`` at
        ``zp`` (exact for the affine quantities of a single block, see the module docstring)."""
        dq = d.get(name)
        return self.get(name) - dq @ zp, dq


@dataclass(frozen=True)
class LoopGrad:
    """Derivatives of the quantities of :class:`LoopTerms`: each attribute ``(K, n)``."""

    t: LoopTerms
    Cfa: np.ndarray
    Cfp: np.ndarray

    def _c(self, a: np.ndarray) -> np.ndarray:
        return a[:, None]

    @cached_property
    def Da(self) -> np.ndarray:
        return -self._c(self.t.grid.Gam) * self.Cfa

    @cached_property
    def A(self) -> np.ndarray:
        g = self.t.grid
        return self._c(g.Ga - g.Gam) * self.Cfa

    @cached_property
    def Dp(self) -> np.ndarray:
        g = self.t.grid
        return -self._c(g.Gpm * g.Dm) * self.Cfp

    @cached_property
    def Den(self) -> np.ndarray:
        t, g = self.t, self.t.grid
        return self.A * t.Dp[:, None] + t.A[:, None] * self.Dp + self._c(g.D * g.B) * self.Cfp

    @cached_property
    def Num(self) -> np.ndarray:
        return self.Da * self.t.Dp[:, None] + self.t.Da[:, None] * self.Dp

    @cached_property
    def P0(self) -> np.ndarray:
        return self.A

    @cached_property
    def P3(self) -> np.ndarray:
        return np.zeros_like(self.Cfa)

    @cached_property
    def one(self) -> np.ndarray:
        return np.zeros_like(self.Cfa)

    @cached_property
    def Q(self) -> np.ndarray:
        g = self.t.grid
        return -self._c(g.Gpm * g.Dm) * self.A

    @cached_property
    def sg_p(self) -> np.ndarray:
        return self.Cfp * self.t.Q[:, None] + self.t.Cfp[:, None] * self.Q

    @cached_property
    def sg_a(self) -> np.ndarray:
        g = self.t.grid
        return self._c(g.Ga - g.Gam) * self.Cfa

    @cached_property
    def noise_acc(self) -> np.ndarray:
        t, g = self.t, self.t.grid
        return -self._c(g.Ga / g.s ** 2) * (self.Cfa * t.Dp[:, None] + (g.Ca + t.Cfa)[:, None] * self.Dp)

    @cached_property
    def noise_gyro(self) -> np.ndarray:
        return -self._c(self.t.grid.B) * self.Dp

    @cached_property
    def noise_ccd(self) -> np.ndarray:
        return -self.Cfp * self._c(self.t.grid.B)

    @property
    def dm_u(self) -> np.ndarray:
        return self.Num - 0.5 * self.Den

    @property
    def dm_r_a(self) -> np.ndarray:
        t, g = self.t, self.t.grid
        return self.A * t.Dp[:, None] + (t.A - g.s * g.B)[:, None] * self.Dp - 0.5 * self.Den

    @property
    def dm_v(self) -> np.ndarray:
        t = self.t
        return self.A * t.Dp[:, None] + t.A[:, None] * self.Dp - 0.5 * self.Den

    @property
    def sg_p0(self) -> np.ndarray:
        g = self.t.grid
        return self.Cfp * self._c(g.D * g.B - g.Gpm * g.Dm * g.A0)

    def get(self, name: str) -> np.ndarray:
        return getattr(self, name)


def loop_terms(grid: Grid, Cfa: Any, Cfp: Any, *, GpmCfp: np.ndarray | None = None) -> LoopTerms:
    """The loop quantities of compensator responses ``Cfa``, ``Cfp`` on ``grid``.

    Parameters
    ----------
    grid : Grid
    Cfa, Cfp : array_like of complex
        Responses at the grid's frequencies, shape ``(K,)`` or ``(K, m)`` (scalars broadcast).
    GpmCfp : ndarray, optional
        ``Gp~ Cfp`` evaluated as one product (the zero of ``Cfp`` at ``s = 0`` cancels the
        integrator of ``Gp~``, which matters at very low frequency); else ``Gp~ * Cfp``.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> g = Grid.build(LoopBlocks.from_platform(load_platform()), hz_to_rad([1.0, 10.0]))
    >>> t = loop_terms(g, 0.0, 0.0)       # three loops: E_dual = E_0
    >>> bool(np.allclose(t.Edual, 1 / g.P3))
    True
    """
    g = grid
    cfa = np.asarray(Cfa, complex)
    cfp = np.asarray(Cfp, complex)
    shape = np.broadcast_shapes(cfa.shape, cfp.shape, (1,))
    if len(shape) == 1:
        shape = np.broadcast_shapes(shape, g.w.shape)
    elif shape[0] == 1:
        shape = (len(g.w),) + shape[1:]
    cfa, cfp = np.broadcast_to(cfa, shape), np.broadcast_to(cfp, shape)
    c = (lambda a: a) if len(shape) == 1 else (lambda a: a.reshape(a.shape + (1,) * (len(shape) - 1)))
    A = c(g.A0) + c(g.Ga - g.Gam) * cfa
    Da = 1.0 - c(g.Gam) * cfa
    gc = c(g.Gpm) * cfp if GpmCfp is None else np.asarray(GpmCfp)
    Dp = 1.0 - gc * c(g.Dm)
    DB = c(g.D * g.B)
    Den = A * Dp + (c(g.Cp) + cfp) * DB
    P0 = A + c(g.Cp) * DB
    return LoopTerms(grid=g, Cfa=cfa, Cfp=cfp, Da=Da, Dp=Dp, A=A, Den=Den, P0=P0)


@dataclass(frozen=True)
class LoopResponse:
    """Closed-loop frequency responses at angular frequencies ``w`` [rad/s].

    All arrays are complex, shape ``(n,)``. Names follow DESIGN.md §2.
    """

    w: np.ndarray
    E0: np.ndarray
    Eacc: np.ndarray
    Edual: np.ndarray
    T: np.ndarray
    Da: np.ndarray
    Dp: np.ndarray
    A: np.ndarray
    B: np.ndarray
    P3: np.ndarray
    P0: np.ndarray
    Den: np.ndarray
    small_gain_p: np.ndarray
    small_gain_a: np.ndarray
    noise_acc: np.ndarray
    noise_gyro: np.ndarray
    noise_ccd: np.ndarray

    @property
    def f_hz(self) -> np.ndarray:
        """Frequencies [Hz]."""
        return self.w / (2 * np.pi)


def loop_response(blocks: LoopBlocks, w: Any, *, Ga_frf: np.ndarray | None = None,
                  pade_order: int | None = None) -> LoopResponse:
    """Evaluate the exact closed forms at angular frequencies ``w`` [rad/s].

    Parameters
    ----------
    blocks : LoopBlocks
    w : array_like
        Angular frequencies [rad/s], all > 0 (the integrators make ``w = 0`` singular).
    Ga_frf : ndarray of complex, optional
        Measured response of the true plant at ``w``, used in place of ``blocks.Ga``
        (the small-gain bound on data, DESIGN.md §2). It replaces the hold delay too.
    pade_order : int, optional
        Replace each exact delay ``exp(-s tau)`` by its Padé approximant of this order
        (to compare with a rational realisation); exact delays when omitted.

    Returns
    -------
    LoopResponse

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> r = loop_response(LoopBlocks.from_platform(p, p.design("paper")), hz_to_rad([1.0, 10.0]))
    >>> [round(float(v), 2) for v in 20 * np.log10(np.abs(r.Edual / r.E0))]
    [-6.45, -9.43]
    """
    g = Grid.build(blocks, w, Ga_frf, pade_order)
    s = g.s
    t = loop_terms(g, blocks.Cfa(s), blocks.Cfp(s), GpmCfp=(blocks.Gp_model * blocks.Cfp)(s))
    with np.errstate(divide="ignore", invalid="ignore"):
        sg_p = np.abs(t.Cfp) * np.abs(g.D * g.B - g.Gpm * g.Dm * t.A) / np.abs(t.P0)
        sg_a = np.abs(t.sg_a) / np.abs(g.P3)
    return LoopResponse(
        w=g.w, E0=1.0 / g.P3, Eacc=t.Da / t.P0, Edual=t.Edual, T=g.Cp * g.B / t.Den,
        Da=t.Da, Dp=t.Dp, A=t.A, B=g.B, P3=g.P3, P0=t.P0, Den=t.Den,
        small_gain_p=sg_p, small_gain_a=sg_a,
        noise_acc=t.noise_acc / t.Den, noise_gyro=t.noise_gyro / t.Den, noise_ccd=t.noise_ccd / t.Den,
    )
