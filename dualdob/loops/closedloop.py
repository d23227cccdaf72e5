"""Closed-loop state space of the dual-DOB structure, built block by block.

Each block of DESIGN.md §2 is realised on its own (balanced, :func:`dualdob.lti.balanced_ss`)
and connected with python-control's :func:`control.interconnect` by signal names, exactly
as the block diagram reads. The delays ``D`` (CCD), ``D~`` (observer model) and the
fast-loop hold delay are Padé approximants of a stated order. The observers are realised
as proper filter pairs, ``Cfa d_a = Cfa a_m - (Cfa Ga~) u`` and
``Cfp d_p = Cfp th_m - (Cfp Gp~ D~) v``, never with a free integrator.

This is both the realisation used for the continuous-time stability verdict and an
independent oracle for the closed forms of :mod:`dualdob.loops.algebra`.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from dualdob.lti import Rational, balanced_ss

from .algebra import LoopBlocks, pade_rational

__all__ = ["DEFAULT_PADE_ORDER", "closed_loop_ss", "StabilityReport", "continuous_stability", "pade_rational"]

#: Padé order of each delay in the continuous-time stability check.
DEFAULT_PADE_ORDER = 6


def _ss(g: Rational, name: str, inp: str, out: str) -> control.StateSpace:
    A, B, C, D = balanced_ss(g)
    return control.ss(A, B, C, D, name=name, inputs=[inp], outputs=[out])


def _plant_ss(Ga: Rational) -> control.StateSpace:
    """One minimal realisation of the mirror with outputs angle, rate and acceleration.

    ``th_p = (Ga / s^2) u`` after cancelling the zeros of ``Ga`` at the origin (a
    spring-restrained mirror has them: its angle is not a free double integrator, and
    realising ``Ga`` followed by two integrators would leave uncontrollable modes at
    ``s = 0``). With ``x' = A x + B u``, ``th_p = C x``: ``w_p = C A x + C B u`` and
    ``a_p = C A^2 x + C A B u``; ``C B = 0`` because ``Ga / s^2`` has relative degree >= 2.
    """
    g_th = Ga * Rational(np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    A, B, C, D = balanced_ss(g_th)
    Cw, Dw = C @ A, C @ B
    Ca_, Da_ = C @ A @ A, C @ A @ B
    return control.ss(A, B, np.vstack([C, Cw, Ca_]), np.vstack([D, Dw, Da_]),
                      name="plant", inputs=["u_h"], outputs=["th_p", "w_p", "a_p"])


def closed_loop_ss(blocks: LoopBlocks, *, pade_order: int = DEFAULT_PADE_ORDER) -> control.StateSpace:
    """Interconnected closed loop, inputs ``th_d, th_ref, n_a, n_w, n_th``, output ``th``.

    Parameters
    ----------
    blocks : LoopBlocks
    pade_order : int
        Order of the Padé approximant of each delay.

    Returns
    -------
    control.StateSpace
        Inputs ``["th_d", "d_vel", "d_acc", "th_ref", "n_a", "n_w", "n_th"]``: the base
        disturbance angle [rad] and its rate [rad/s] and acceleration [rad/s^2] as the gyro
        and accelerometer see them, the reference [rad], and the accelerometer, gyro and CCD
        noises [rad/s^2, rad/s, rad]. Outputs ``["th", "u"]`` (line of sight [rad], command [V]).
    """
    plant = _plant_ss(blocks.Ga)
    D = pade_rational(blocks.delay_s, pade_order)
    Dm = pade_rational(blocks.model_delay_s, pade_order)
    Dh = pade_rational(blocks.plant_dead_time_s, pade_order)
    parts = [
        _ss(Dh, "hold", "u", "u_h"),
        plant,
        _ss(D, "ccd", "th", "th_del"),
        _ss(blocks.Cp, "Cp", "e_p", "v_p"),
        _ss(blocks.Cfp, "Cfp", "th_m", "cfp_th"),
        _ss(blocks.Cfp * blocks.Gp_model, "CfpGp", "v_obs", "cfp_v"),
        _ss(Dm, "model_delay", "v", "v_obs"),  # in series, never expanded into one polynomial
        _ss(blocks.Cv, "Cv", "e_v", "r_a"),
        _ss(blocks.Ca, "Ca", "e_a", "u_c"),
        _ss(blocks.Cfa, "Cfa", "a_m", "cfa_a"),
        _ss(blocks.Cfa * blocks.Ga_model, "CfaGa", "u", "cfa_u"),
    ]
    # Summing junctions (DESIGN.md §2): th = th_p + th_d, a = a_p + s^2 th_d, w = w_p + s th_d.
    # A proper realisation cannot differentiate th_d, so the sensors see the disturbance
    # through separate inputs d_vel (= s th_d) and d_acc (= s^2 th_d):
    # th/th_d = H[th_d] + s H[d_vel] + s^2 H[d_acc].
    sums = [
        control.summing_junction(["th_p", "th_d"], "th", name="sum_th"),
        control.summing_junction(["a_p", "d_acc", "n_a"], "a_m", name="sum_a"),
        control.summing_junction(["w_p", "d_vel", "n_w"], "w_m", name="sum_w"),
        control.summing_junction(["th_del", "n_th"], "th_m", name="sum_ccd"),
        control.summing_junction(["th_ref", "-th_m"], "e_p", name="sum_ep"),
        control.summing_junction(["v_p", "-cfp_th", "cfp_v"], "v", name="sum_v"),
        control.summing_junction(["v", "-w_m"], "e_v", name="sum_ev"),
        control.summing_junction(["r_a", "-a_m"], "e_a", name="sum_ea"),
        control.summing_junction(["u_c", "-cfa_a", "cfa_u"], "u", name="sum_u"),
    ]
    return control.interconnect(
        parts + sums,
        inplist=["th_d", "d_vel", "d_acc", "th_ref", "n_a", "n_w", "n_th"],
        outlist=["th", "u"],
        check_unused=False,
    )


@dataclass(frozen=True)
class StabilityReport:
    """Continuous-time closed-loop stability verdict.

    Attributes
    ----------
    stable : bool
        Every closed-loop pole has real part below ``-tol``.
    max_real_part : float
        Largest real part of the closed-loop poles [rad/s].
    method : str
        How the poles were obtained.
    poles : ndarray of complex
        Closed-loop poles [rad/s].
    """

    stable: bool
    max_real_part: float
    method: str
    poles: np.ndarray


def continuous_stability(blocks: LoopBlocks, *, pade_order: int = DEFAULT_PADE_ORDER,
                         tol: float = 1e-7) -> StabilityReport:
    """Nominal stability from the eigenvalues of :func:`closed_loop_ss`.

    Parameters
    ----------
    blocks : LoopBlocks
    pade_order : int
        Padé order of each delay.
    tol : float
        A pole with real part ``>= -tol`` [rad/s] counts as unstable (integrators
        left free in an observer give a pole at 0 and are refused).
    """
    sys = closed_loop_ss(blocks, pade_order=pade_order)
    poles = np.linalg.eigvals(sys.A) if sys.nstates else np.zeros(0, complex)
    mr = float(np.max(poles.real)) if poles.size else -np.inf
    return StabilityReport(
        stable=bool(mr < -tol),
        max_real_part=mr,
        method=f"eigenvalues of the continuous closed loop, each delay as a Padé approximant of order {pade_order}",
        poles=poles,
    )
