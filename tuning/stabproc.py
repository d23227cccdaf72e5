"""The stability check in a helper process, so that its imports overlap the tuning.

:func:`dualdob.tuning.optimize.check_stability` needs ``dualdob.sim`` (numba, scipy.signal;
~0.4 s to import and ~0.4 s to load the compiled kernel) and python-control for the
continuous verdict (~0.6 s). None of it is needed before the design exists. ``dualdob tune``
therefore starts :class:`StabilityHelper` first: a child interpreter that imports those
modules and runs the check once on the bundled reference platform (loading the numba cache)
while the parent imports cvxpy and searches. The parent then sends ``(platform, design)``
(pickled, length-prefixed, over the child's stdin) and reads back ``(stable, detail)``.

The verdict is the same function either way. If the child is not available (failed to start,
died, or answered garbage) the check runs in-process, so the helper can only save time.
"""

from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
from typing import Any

__all__ = ["StabilityHelper"]

_CHILD = "from dualdob.tuning.stabproc import _serve; _serve()"


def _send(f: Any, obj: Any) -> None:
    b = pickle.dumps(obj)
    f.write(struct.pack("<Q", len(b)) + b)
    f.flush()


def _recv(f: Any) -> Any:
    h = f.read(8)
    if len(h) < 8:
        raise EOFError("helper closed the pipe")
    (n,) = struct.unpack("<Q", h)
    return pickle.loads(f.read(n))


def _serve() -> None:
    """Child side: warm up, then answer requests until stdin closes."""
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr   # nothing else may write to the answer pipe
    from dualdob.platform import load_platform

    from .optimize import check_stability

    try:
        p = load_platform()
        check_stability(p, p.design("paper") if "paper" in p.designs else None)  # imports + numba cache
    except Exception:  # noqa: BLE001 -- warm-up only; the real request reports its own errors
        pass
    while True:
        try:
            platform, design, kw = _recv(inp)
        except EOFError:
            return
        try:
            _send(out, ("ok", check_stability(platform, design, **kw)))
        except Exception as exc:  # noqa: BLE001 -- sent back and re-raised in the parent
            _send(out, ("error", exc))


class StabilityHelper:
    """Callable like :func:`check_stability`; runs it in a warm child process.

    Use as a context manager (the child is stopped on exit).
    """

    def __init__(self) -> None:
        self.proc: subprocess.Popen[bytes] | None = None
        try:
            self.proc = subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                         env={**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1",
                                              "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"})
        except OSError:
            self.proc = None
        self.used_helper = False

    def __call__(self, platform: Any, design: Any, **kw: Any) -> tuple[bool, dict[str, Any]]:
        if self.proc is not None and self.proc.poll() is None:
            try:
                _send(self.proc.stdin, (platform, design, kw))
                tag, val = _recv(self.proc.stdout)
            except (OSError, EOFError, pickle.PickleError, struct.error):
                tag, val = "dead", None
            if tag == "ok":
                self.used_helper = True
                return val
            if tag == "error":
                raise val
        from .optimize import check_stability

        return check_stability(platform, design, **kw)

    def close(self) -> None:
        if self.proc is not None:
            try:
                if self.proc.stdin:
                    self.proc.stdin.close()
                if self.proc.poll() is None:
                    # its answer is in (or it was never asked, e.g. bad input): no need to wait
                    # for the interpreter's teardown (~0.4 s with numba loaded)
                    self.proc.kill()
                self.proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
            finally:
                if self.proc.stdout:
                    self.proc.stdout.close()
            self.proc = None

    def __enter__(self) -> "StabilityHelper":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
