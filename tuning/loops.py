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
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from dualdob.lti import Rational
from dualdob.platform import Design, Platform

__all__ = ["LoopBlocks", "LoopResponse", "loop_response", "hz_to_rad"]


def hz_to_rad(f_hz: Any) -> np.ndarray:
    """Convert frequencies [Hz] to angular frequencies [rad/s]."""
    return 2.0 * np.pi * np.asarray(f_hz, dtype=float)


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

    @classmethod
    def from_platform(cls, platform: Platform, design: Design | None = None) -> "LoopBlocks":
        """Blocks of ``platform`` with ``design`` (the three-loop structure when ``None``).

        A design carrying its own models (``Design.Ga_model`` etc.) overrides the
        platform's observer models.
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
        )

    def with_(self, **changes: Any) -> "LoopBlocks":
        """A copy with some blocks replaced."""
        return replace(self, **changes)

    def blocks_dict(self) -> dict[str, dict[str, list[float]]]:
        """``{"Ga": {"num":..., "den":...}, ...}`` (the ``blocks`` of ``analyze --json``)."""
        names = ["Ga", "Ga_model", "Gp_model", "Ca", "Cv", "Cp", "Cfa", "Cfp"]
        return {n: getattr(self, n).to_dict() for n in names}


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
    """
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise ValueError("frequencies must be finite and > 0 rad/s")
    s = 1j * w
    if pade_order is None:
        def delay(tau: float) -> np.ndarray:
            return np.exp(-s * tau)
    else:
        from .closedloop import pade_rational

        def delay(tau: float) -> np.ndarray:
            return pade_rational(tau, pade_order)(s)
    if Ga_frf is None:
        Ga = blocks.Ga(s) * delay(blocks.plant_delay_s)
    else:
        Ga = np.asarray(Ga_frf, dtype=complex)
        if Ga.shape != w.shape:
            raise ValueError(f"Ga_frf has shape {Ga.shape} but w has shape {w.shape}")
    Gam = blocks.Ga_model(s)
    Ca, Cv, Cp = blocks.Ca(s), blocks.Cv(s), blocks.Cp(s)
    Cfa, Cfp = blocks.Cfa(s), blocks.Cfp(s)
    # Gp~ D~ Cfp evaluated as one product: the zero of Cfp at s = 0 cancels Gp~'s integrator.
    GpmCfp = (blocks.Gp_model * blocks.Cfp)(s)
    Gpm = blocks.Gp_model(s)
    D = delay(blocks.delay_s)
    Dm = delay(blocks.model_delay_s)

    GaCa = Ga * Ca
    A0 = 1.0 + GaCa + GaCa * Cv / s
    A = A0 + (Ga - Gam) * Cfa
    B = GaCa * Cv / s**2
    Da = 1.0 - Gam * Cfa
    Dp = 1.0 - GpmCfp * Dm
    P3 = A0 + Cp * D * B
    P0 = A + Cp * D * B
    Den = A * Dp + (Cp + Cfp) * D * B
    with np.errstate(divide="ignore", invalid="ignore"):
        sg_p = np.abs(Cfp) * np.abs(D * B - Gpm * Dm * A) / np.abs(P0)
        sg_a = np.abs((Ga - Gam) * Cfa) / np.abs(P3)
    return LoopResponse(
        w=w,
        E0=1.0 / P3,
        Eacc=Da / P0,
        Edual=Da * Dp / Den,
        T=Cp * B / Den,
        Da=Da, Dp=Dp, A=A, B=B, P3=P3, P0=P0, Den=Den,
        small_gain_p=sg_p,
        small_gain_a=sg_a,
        noise_acc=-Ga * (Ca + Cfa) * Dp / (s**2 * Den),
        noise_gyro=-B * Dp / Den,
        noise_ccd=-(Cp + Cfp) * B / Den,
    )
