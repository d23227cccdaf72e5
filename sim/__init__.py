"""Time-domain simulation of the multi-rate platform (docs/simulator.md).

* :func:`simulate` -- the closed loop (NO-DOB, ACC-DOB, Dual-DOB) under base motion and noise;
* :func:`sweep_experiments` -- the two identification experiments, as a ``SweepFile``;
* :func:`verify` -- the paper's Table 1 disturbance test;
* :func:`multirate_stability` -- exact stability of the discrete multi-rate loop.
"""

from .disturbance import MultiSineDisturbance, SineDisturbance
from .experiments import SWEEP_EXCITATIONS, ga_paper_form, sweep_experiments, velocity_object
from .loop import STRUCTURES, LoopSetup, SimResult, build_loop, noise_sequences, simulate
from .stability import MultirateStability, monodromy_matrix, multirate_stability
from .verify import VerifyResult, VerifyRow, verify

__all__ = [
    "STRUCTURES",
    "SWEEP_EXCITATIONS",
    "SimResult",
    "LoopSetup",
    "simulate",
    "build_loop",
    "noise_sequences",
    "SineDisturbance",
    "MultiSineDisturbance",
    "sweep_experiments",
    "ga_paper_form",
    "velocity_object",
    "verify",
    "VerifyResult",
    "VerifyRow",
    "multirate_stability",
    "MultirateStability",
    "monodromy_matrix",
]
