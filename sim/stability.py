r"""Exact stability of the linear multi-rate discrete loop (monodromy over one CCD frame).

The loop is periodic with the CCD frame: ``ratio`` fast steps (plant ZOH-discretised, fast
filters, held velocity command) and one CCD step (shift registers for the CCD latency and
the observer model delay, the position-loop filters). With noise, disturbance and limits
off it is linear, so the map from the full state at the start of a frame (just before the
CCD sample) to the state one frame later is a matrix ``M`` (the monodromy matrix of the
lifted system). The loop is asymptotically stable iff the spectral radius ``rho(M) < 1``.

``M`` is built column by column by running the very kernel that simulates the loop
(:func:`dualdob.sim.kernel.run_loop`) for one frame from each unit state vector, so the
verdict is about exactly the loop the simulator runs (same timing, same discrete filters),
not about a second model of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualdob.discretize import DiscreteDesign
from dualdob.platform import Design, Platform

from .kernel import N_OUT, run_loop
from .loop import LoopSetup, build_loop

__all__ = ["MultirateStability", "multirate_stability", "monodromy_matrix", "active_states"]


@dataclass(frozen=True)
class MultirateStability:
    """Stability verdict of the multi-rate discrete loop.

    Attributes
    ----------
    stable : bool
        ``spectral_radius < 1 - tol``.
    spectral_radius : float
        Largest eigenvalue modulus of the one-frame monodromy matrix.
    method : str
    n_states : int
        Dimension of the lifted state.
    structure : str
    """

    stable: bool
    spectral_radius: float
    method: str
    n_states: int
    structure: str

    @property
    def log_rate_per_frame(self) -> float:
        """``ln(rho)``: growth (> 0) or decay (< 0) of the slowest mode per CCD frame."""
        return float(np.log(self.spectral_radius)) if self.spectral_radius > 0 else -np.inf


def active_states(setup: LoopSetup) -> np.ndarray:
    """Indices of the state vector the structure uses (observer states of a structure
    without that observer are frozen, which would show as spurious eigenvalues at 1)."""
    ip = setup.iparams
    keep = np.ones(setup.n_state, bool)
    use_cfa, use_cfp, off_cg, md = int(ip[5]), int(ip[6]), int(ip[8]), int(ip[3])
    for j, used in ((2, use_cfa), (3, use_cfa), (5, use_cfp), (6, use_cfp)):
        if not used:
            keep[setup.foff[j]: setup.foff[j] + 2 * (setup.fsec[j + 1] - setup.fsec[j])] = False
    if not use_cfp:
        keep[off_cg: off_cg + md] = False
    return np.flatnonzero(keep)


def monodromy_matrix(setup: LoopSetup) -> np.ndarray:
    """The one-frame state-transition matrix of ``setup`` (closed loop, inputs zero),
    restricted to :func:`active_states`."""
    R = setup.ratio
    idx = active_states(setup)
    n = idx.size
    z = np.zeros(R)
    nth = np.zeros(2)
    out = np.empty((R, N_OUT))
    M = np.empty((n, n))
    p = setup.plant
    for c, i in enumerate(idx):
        xs = np.zeros(setup.n_state)
        xs[i] = 1.0
        run_loop(p.Ad, p.Bd, p.cvec, setup.iparams, setup.fparams, setup.sos, setup.fsec, setup.foff, xs, 0,
                 z, z, z, z, z, nth, z, z, out)
        M[:, c] = xs[idx]
    return M


def multirate_stability(platform: Platform, design: Design | None, *, structure: str | None = None,
                        discrete: DiscreteDesign | None = None, tol: float = 1e-9) -> MultirateStability:
    """Exact stability of the discrete multi-rate loop of ``platform`` with ``design``.

    Parameters
    ----------
    platform : Platform
    design : Design or None
        ``None``: the three loops without observers.
    structure : {"no_dob", "acc_dob", "dual_dob"}, optional
        Default ``"dual_dob"`` with a design, ``"no_dob"`` without.
    discrete : DiscreteDesign, optional
        Discrete filters (default :func:`dualdob.discretize.discretize_design`).
    tol : float
        Stability needs ``rho < 1 - tol``.

    Returns
    -------
    MultirateStability
    """
    if structure is None:
        structure = "no_dob" if design is None and discrete is None else "dual_dob"
    setup = build_loop(platform, design, structure=structure, discrete=discrete)
    M = monodromy_matrix(setup)
    nst = M.shape[0]
    if not np.all(np.isfinite(M)):
        rho = np.inf
    else:
        rho = float(np.max(np.abs(np.linalg.eigvals(M))))
    return MultirateStability(
        stable=bool(rho < 1.0 - tol), spectral_radius=rho,
        method=(f"spectral radius of the one-frame monodromy matrix ({nst} states: plant ZOH at "
                f"{platform.rates.fast_hz:g} Hz, {setup.ratio} fast steps per CCD frame, CCD latency and "
                f"model delay as shift registers), built by running the simulation kernel from each unit state"),
        n_states=nst, structure=structure,
    )
