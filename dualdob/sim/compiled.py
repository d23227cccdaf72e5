r"""The numba-compiled kernel, built from the plain source in :mod:`dualdob.sim.kernel`.

:mod:`dualdob.sim.kernel` is the one source of the inner loop; it imports no numba, so it
can be interpreted (the stability test does that for small monodromy matrices). This module
is where numba comes in (importing it and loading the cached machine code are a fixed cost
per process, recorded by ``bench/bench_sim.py`` and ``bench/bench_imports.py``), and only the
time-domain simulation and large stability tests import it.

Mechanism. A jitted function resolves its global names (the helpers it calls, ``np``,
the ``MODE_*`` constants) in its ``__globals__`` when it is compiled. The plain functions'
globals are the kernel module, where ``_sos_step`` etc. are plain Python, which numba's
nopython mode cannot call. So each function named in
:data:`dualdob.sim.kernel.KERNEL_FUNCTIONS` is re-created from its own code object
(``types.FunctionType(code, globals, ...)``: same bytecode, same source lines, no copy of
the source) with one new globals mapping -- a copy of the kernel module's namespace in which
those names are then replaced by the jitted dispatchers -- and jitted with
``njit(cache=True)``. Numba compiles lazily, at the first call, by which time the mapping
holds every dispatcher, so the order does not matter.

Caching. Numba keys the on-disk cache (``sim/__pycache__/kernel.run_loop-<line>.py311.nb*``)
by the function's source file, qualified name and first line, and invalidates it when
``kernel.py``'s modification time or size changes; the re-created functions keep the code
objects of ``kernel.py``, so they cache exactly like decorated functions there (a second
process loads the machine code, it does not recompile: ``bench/bench_sim.py`` prints the
first-call time). The cache is not invalidated by edits to this file alone; if the
mechanism here changes, delete the ``kernel.*.nb*`` files.
"""

from __future__ import annotations

import types
from typing import Any

from numba import njit

from . import kernel as _source

__all__ = ["run_loop", "is_loaded"]


def _build() -> dict[str, Any]:
    namespace = dict(vars(_source))
    namespace["__name__"] = __name__
    jitted: dict[str, Any] = {}
    for name in _source.KERNEL_FUNCTIONS:
        fn = getattr(_source, name)
        clone = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__, fn.__closure__)
        clone.__qualname__ = fn.__qualname__
        clone.__doc__ = fn.__doc__
        clone.__kwdefaults__ = fn.__kwdefaults__
        jitted[name] = njit(cache=True)(clone)
    namespace.update(jitted)
    return jitted


_JITTED = _build()

#: The compiled :func:`dualdob.sim.kernel.run_loop` (same signature and semantics).
run_loop = _JITTED["run_loop"]


def is_loaded() -> bool:
    """True once :data:`run_loop` has machine code in this process (compiled or loaded from cache)."""
    return bool(run_loop.signatures)
