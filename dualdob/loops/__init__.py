"""Loop algebra and analysis of the three loops with the dual DOB.

The exact closed forms of the block diagram (:mod:`.algebra`), the continuous closed loop's
realisation and stability (:mod:`.closedloop`), loop-breaking points and disk margins
(:mod:`.diskmargin`), classical margins (:mod:`.margins`), sensor-noise and jitter budgets
(:mod:`.noise`, :mod:`.jitter`) and the one-call analysis of a design (:mod:`.analysis`).

This package sits below the tuner: ``dualdob.tuning`` optimises over these quantities, and
``analyze``, the application layer and the fleet read them without importing the optimiser.
"""

from .algebra import (
    Grid,
    LoopBlocks,
    LoopResponse,
    LoopTerms,
    frequency_grid,
    hz_to_rad,
    in_band,
    loop_response,
    loop_terms,
)
from .noise import NoiseBudget, noise_budget

__all__ = [
    "Grid", "LoopBlocks", "LoopResponse", "LoopTerms", "loop_terms", "loop_response",
    "frequency_grid", "in_band", "hz_to_rad", "noise_budget", "NoiseBudget",
]
