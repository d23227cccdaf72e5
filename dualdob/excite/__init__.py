"""Excitation design: the signal a rig plays, its lines, and the files that carry it.

Domain layer: imports only the core. :mod:`~dualdob.excite.lines` (which DFT bins),
:mod:`~dualdob.excite.crest` (phases, crest-factor minimisation), :mod:`~dualdob.excite.design`
(the :class:`Excitation` record and its designers), :mod:`~dualdob.excite.noise` (per-line FRF
variance of a design under a given output noise), :mod:`~dualdob.excite.writers` (CSV, MAT, C
header, sweep-file skeleton).
"""

from .crest import crest_factor, minimise_crest, random_phases, schroeder_phases, synthesize
from .design import KINDS, MULTISINE_KINDS, Excitation, StepTable, chirp, design_multisine, shaped_amplitudes, stepped_sine
from .lines import DEFAULT_LINES, FAMILIES, LineGrid, line_grid, period_samples

__all__ = ["crest_factor", "minimise_crest", "random_phases", "schroeder_phases", "synthesize", "KINDS",
           "MULTISINE_KINDS", "Excitation", "StepTable", "chirp", "design_multisine", "shaped_amplitudes",
           "stepped_sine", "DEFAULT_LINES", "FAMILIES", "LineGrid", "line_grid", "period_samples"]
