"""Time-domain simulation of the multi-rate platform (docs/simulator.md).

* :func:`simulate` -- the closed loop (NO-DOB, ACC-DOB, Dual-DOB) under base motion and noise;
* :func:`sweep_experiments` -- the two identification experiments, as a ``SweepFile``;
* :func:`verify` -- the paper's Table 1 disturbance test;
* :func:`multirate_stability` -- exact stability of the discrete multi-rate loop.

The public names are imported lazily (PEP 562 module ``__getattr__``): ``import dualdob.sim``
imports nothing, ``from dualdob.sim import multirate_stability`` imports only
:mod:`dualdob.sim.stability` and what it needs (no numba, no h5py), and numba is imported
only when a simulation runs (:mod:`dualdob.sim.compiled`).
"""

from __future__ import annotations

import sys
import types
from typing import TYPE_CHECKING, Any

from dualdob.lazy import lazy_exports

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from .disturbance import MultiSineDisturbance, RandomPhaseMultisine, SineDisturbance
    from .experiments import SWEEP_EXCITATIONS, sweep_experiments
    from .loop import STRUCTURES, LoopSetup, SimResult, build_loop, noise_sequences, simulate
    from .stability import MultirateStability, monodromy_matrix, multirate_stability
    from .verify import VerifyResult, VerifyRow, verify

#: Public name -> submodule that defines it.
_EXPORTS = {
    "STRUCTURES": "loop",
    "SWEEP_EXCITATIONS": "experiments",
    "SimResult": "loop",
    "LoopSetup": "loop",
    "simulate": "loop",
    "build_loop": "loop",
    "noise_sequences": "loop",
    "SineDisturbance": "disturbance",
    "MultiSineDisturbance": "disturbance",
    "RandomPhaseMultisine": "disturbance",
    "sweep_experiments": "experiments",
    "verify": "verify",
    "VerifyResult": "verify",
    "VerifyRow": "verify",
    "multirate_stability": "stability",
    "MultirateStability": "stability",
    "monodromy_matrix": "stability",
}

__all__ = list(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


class _Package(types.ModuleType):
    """Keeps ``dualdob.sim.verify`` the *function*, as the eager package did.

    Importing the submodule ``dualdob.sim.verify`` makes the import system set the
    package attribute ``verify`` to that submodule, which would shadow the public function
    of the same name for later ``from dualdob.sim import verify``; this binds the function
    instead (the submodule stays in ``sys.modules`` for ``from dualdob.sim.verify import ...``).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if (isinstance(value, types.ModuleType) and value.__name__ == f"{self.__name__}.{name}"
                and _EXPORTS.get(name) == name):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
