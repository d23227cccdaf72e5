"""The block diagram of DESIGN.md §2 as signal equations: the oracle the loop tests share.

``tests/test_loops.py`` solves the closed diagram and ``tests/test_diskmargin.py`` the diagram
broken at u, r_a or v; both evaluate the blocks here and take the plant and sensor equations
from here, written from the diagram and nothing else (not from :mod:`dualdob.loops.algebra`).
Delays are exact (``exp(-s T)``). No name here starts with ``test``: pytest collects none of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualdob.loops.algebra import LoopBlocks

__all__ = ["DiagramAt", "diagram_at", "plant_equations"]


@dataclass(frozen=True)
class DiagramAt:
    """Every block of the diagram at one complex frequency ``s`` [rad/s].

    Attributes
    ----------
    s : complex
    Ga : complex
        True plant with its input delay, ``Ga(s) exp(-s T_plant)`` [rad/s^2 per V].
    Ga_model, Gp_model : complex
        The observers' models Ga~, Gp~.
    Ca, Cv, Cp, Cfa, Cfp : complex
        Controllers and observer filters.
    D, Dm : complex
        CCD latency ``exp(-s T)`` and the model delay D~ ``exp(-s T~)``.
    """

    s: complex
    Ga: complex
    Ga_model: complex
    Gp_model: complex
    Ca: complex
    Cv: complex
    Cp: complex
    Cfa: complex
    Cfp: complex
    D: complex
    Dm: complex


def diagram_at(b: LoopBlocks, s: complex) -> DiagramAt:
    """The blocks of ``b`` evaluated at ``s`` (exact delays)."""
    return DiagramAt(s=s, Ga=b.Ga(s) * np.exp(-s * b.plant_delay_s), Ga_model=b.Ga_model(s), Gp_model=b.Gp_model(s),
                     Ca=b.Ca(s), Cv=b.Cv(s), Cp=b.Cp(s), Cfa=b.Cfa(s), Cfp=b.Cfp(s),
                     D=np.exp(-s * b.delay_s), Dm=np.exp(-s * b.model_delay_s))


def plant_equations(M: np.ndarray, r: np.ndarray, x: DiagramAt, u: int, *, th_d: complex = 0.0, n_a: complex = 0.0,
                    n_w: complex = 0.0, n_th: complex = 0.0) -> None:
    """Write the plant and sensor equations into rows 0-3 of ``M z = r``.

    The first four unknowns of ``z`` are th, a_m, w_m, th_m; ``u`` is the index of the command
    the plant receives. Rows: ``th = Ga u / s^2 + th_d``; ``a_m = s^2 th + n_a``;
    ``w_m = s th + n_w``; ``th_m = D th + n_th``.
    """
    s = x.s
    th, am, wm, thm = range(4)
    M[0, th] = 1; M[0, u] = -x.Ga / s**2; r[0] = th_d  # noqa: E702
    M[1, am] = 1; M[1, th] = -s**2; r[1] = n_a  # noqa: E702
    M[2, wm] = 1; M[2, th] = -s; r[2] = n_w  # noqa: E702
    M[3, thm] = 1; M[3, th] = -x.D; r[3] = n_th  # noqa: E702
