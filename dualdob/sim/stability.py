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

Engines. The kernel's one source (:mod:`dualdob.sim.kernel`) runs either interpreted (plain
Python, no numba import) or compiled (:mod:`dualdob.sim.compiled`, numba); both give the
same matrix bit for bit (same floating-point operations in the same order; tested). The
work is ``W = n_active x ratio`` fast steps (1500 on the reference platform). Interpreting
costs about :data:`INTERPRETED_S_PER_STEP` per step; the compiled kernel costs, once per
process, importing numba and loading its cached machine code (:data:`COMPILED_LOAD_S`), then
a small per-step cost. ``engine="auto"`` therefore runs compiled if the compiled kernel is
already loaded in this process, and otherwise interprets while the interpreted work of the
whole process, this call included, stays within :data:`AUTO_INTERPRET_BUDGET` steps (the
crossover ``COMPILED_LOAD_S / INTERPRETED_S_PER_STEP``; measured by ``bench/bench_sim.py``
on the 2-core reference machine); beyond it, it loads the compiled kernel. That is the
ski-rental rule: a single small check (the tuner's) never pays for numba, a Monte-Carlo loop
of checks pays at most about twice the better of the two, and a large platform (work above the
budget) goes straight to the compiled kernel. The per-step and load figures, and the crossover
they give, are in the record of ``bench/bench_sim.py --stability-only`` (fresh processes).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Callable

import numpy as np

from dualdob.discretize import DiscreteDesign
from dualdob.errors import SpecificationError, UnstableDesignError
from dualdob.platform import Design, Platform

from . import kernel as _kernel
from .kernel import N_OUT
from .loop import STRUCTURES, LoopSetup, build_loop

__all__ = ["MultirateStability", "multirate_stability", "require_stable", "monodromy_matrix", "active_states", "choose_engine",
           "ENGINES", "AUTO_INTERPRET_BUDGET"]

#: Accepted ``engine`` values.
ENGINES = ("auto", "compiled", "interpreted")
#: Interpreted kernel, wall time per fast step of one column [s] (2-core x86_64, Python 3.11).
INTERPRETED_S_PER_STEP = 28e-6
#: Fresh-process cost of the compiled kernel: ``import numba`` + loading the cached machine code [s].
COMPILED_LOAD_S = 0.45
#: ``engine="auto"`` interprets while the process's interpreted work stays within this many
#: fast steps (``COMPILED_LOAD_S / INTERPRETED_S_PER_STEP``, rounded).
AUTO_INTERPRET_BUDGET = 16_000
_interpreted_steps = 0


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
    engine : str
        ``"compiled"`` or ``"interpreted"``: the kernel that built the matrix.
    """

    stable: bool
    spectral_radius: float
    method: str
    n_states: int
    structure: str
    engine: str = "compiled"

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


def _compiled_loaded() -> bool:
    mod = sys.modules.get(f"{__package__}.compiled")
    return mod is not None and mod.is_loaded()


def choose_engine(setup: LoopSetup, engine: str = "auto") -> str:
    """The engine :func:`monodromy_matrix` runs for ``engine`` (``"compiled"`` or ``"interpreted"``).

    ``"auto"``: compiled if the compiled kernel is already loaded in this process; else
    interpreted while the process's interpreted work (this call's ``n_active x ratio`` fast
    steps included) is within :data:`AUTO_INTERPRET_BUDGET`; else compiled (module docstring).

    Raises
    ------
    SpecificationError
        ``engine`` not one of :data:`ENGINES`.
    """
    if engine not in ENGINES:
        raise SpecificationError(f"engine {engine!r} is unknown; use one of {', '.join(ENGINES)}")
    if engine != "auto":
        return engine
    if _compiled_loaded():
        return "compiled"
    work = active_states(setup).size * setup.ratio
    return "interpreted" if _interpreted_steps + work <= AUTO_INTERPRET_BUDGET else "compiled"


def _run_interpreted(*args: object) -> None:
    """The plain kernel with every array argument passed as a ``memoryview``: indexing one
    yields Python floats/ints, whose arithmetic is faster than numpy scalars' (docs/simulator.md) and the
    same IEEE double operations (the matrix is unchanged bit for bit)."""
    _kernel.run_loop(*(memoryview(a) if isinstance(a, np.ndarray) else a for a in args))


def _kernel_for(engine: str) -> Callable[..., None]:
    if engine == "compiled":
        from .compiled import run_loop

        return run_loop
    return _run_interpreted


def monodromy_matrix(setup: LoopSetup, engine: str = "auto") -> np.ndarray:
    """The one-frame state-transition matrix of ``setup`` (closed loop, inputs zero),
    restricted to :func:`active_states`.

    Parameters
    ----------
    setup : LoopSetup
    engine : {"auto", "compiled", "interpreted"}
        Kernel to run (:func:`choose_engine`; the result is the same bit for bit).

    Returns
    -------
    ndarray, shape (n_active, n_active)
    """
    global _interpreted_steps
    engine = choose_engine(setup, engine)
    run_loop = _kernel_for(engine)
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
    if engine == "interpreted":
        _interpreted_steps += n * R
    return M


def multirate_stability(platform: Platform, design: Design | None, *, structure: str | None = None,
                        discrete: DiscreteDesign | None = None, tol: float = 1e-9,
                        engine: str = "auto") -> MultirateStability:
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
    engine : {"auto", "compiled", "interpreted"}
        Kernel that builds the monodromy matrix (:func:`choose_engine`); the one that ran is
        in ``engine`` and ``method`` of the result.

    Returns
    -------
    MultirateStability
    """
    if structure is None:
        structure = "no_dob" if design is None and discrete is None else "dual_dob"
    setup = build_loop(platform, design, structure=structure, discrete=discrete)
    ran = choose_engine(setup, engine)
    M = monodromy_matrix(setup, engine=ran)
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
        n_states=nst, structure=structure, engine=ran,
    )


def require_stable(platform: Platform, design: Design, *, discrete: DiscreteDesign | None = None,
                   structures: tuple[str, ...] = STRUCTURES) -> dict[str, float]:
    """Refuse a design whose multi-rate loop is unstable in any of ``structures``.

    The one closed-loop check of every command that runs or ships a design (``verify``,
    ``export``): computed here from the compensators and the platform, never read from a
    stability field a design file may carry.

    Parameters
    ----------
    platform : Platform
    design : Design
    discrete : DiscreteDesign, optional
        Discrete filters of the observers (default: the f64 discretisation).
    structures : tuple of str
        Among ``"no_dob"`` (the three loops, without the design), ``"acc_dob"``, ``"dual_dob"``.

    Returns
    -------
    dict of str to float
        Spectral radius over one CCD frame of each structure.

    Raises
    ------
    UnstableDesignError
        A structure's spectral radius is at or above 1.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> rho = require_stable(p, p.design("paper"))
    >>> sorted(rho), all(r < 1 for r in rho.values())
    (['acc_dob', 'dual_dob', 'no_dob'], True)
    """
    radii = {}
    for st in structures:
        ms = multirate_stability(platform, None if st == "no_dob" else design, structure=st,
                                 discrete=None if st == "no_dob" else discrete)
        radii[st] = ms.spectral_radius
        if not ms.stable:
            raise UnstableDesignError(
                f"design '{design.name}' gives an unstable {st} loop on platform '{platform.name}' "
                f"(spectral radius {ms.spectral_radius:.6g} >= 1 over one CCD frame); retune it, e.g. lower the gain of "
                f"{'Cfp' if st == 'dual_dob' else 'Cfa'}"
            )
    return radii
