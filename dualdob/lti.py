"""Continuous-time rational transfer functions, kept as exact coefficient arrays.

A :class:`Rational` is ``num(s) / den(s)`` with coefficients in descending powers of
``s`` (the convention of scipy.signal and of every dualdob file). It evaluates its
frequency response directly from the polynomials (Horner's rule at ``s = j w``), which is
exact to rounding for the low orders used here, and converts to a balanced state space
(:func:`balanced_ss`) or to a python-control ``TransferFunction`` when a realisation is
needed.

Products cancel common factors of ``s`` exactly (trailing zero coefficients), which is
what makes ``Cfp * Gp~`` proper and free of the integrator of ``Gp~`` (DESIGN.md §2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["Rational", "balanced_ss", "parse_rational", "unstable_poles", "ORIGIN_TOL"]


def _trim(c: np.ndarray) -> np.ndarray:
    """Drop leading zero coefficients (keep at least one)."""
    c = np.atleast_1d(np.asarray(c, dtype=float))
    nz = np.flatnonzero(c != 0.0)
    return c[nz[0]:] if nz.size else np.zeros(1)


@dataclass(frozen=True)
class Rational:
    """A SISO rational transfer function ``num(s)/den(s)``.

    Parameters
    ----------
    num, den : array_like
        Coefficients in descending powers of ``s``. ``den`` must not be identically zero.
    """

    num: np.ndarray
    den: np.ndarray

    def __post_init__(self) -> None:
        num = _trim(self.num)
        den = _trim(self.den)
        if not np.any(den):
            raise ValueError("denominator is identically zero")
        if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ValueError("coefficients must be finite")
        object.__setattr__(self, "num", num)
        object.__setattr__(self, "den", den)

    # ----------------------------------------------------------------- constructors
    @classmethod
    def constant(cls, k: float) -> "Rational":
        """The constant transfer function ``k``."""
        return cls(np.array([float(k)]), np.array([1.0]))

    @classmethod
    def s(cls) -> "Rational":
        """The Laplace variable ``s``."""
        return cls(np.array([1.0, 0.0]), np.array([1.0]))

    # ----------------------------------------------------------------- properties
    @property
    def relative_degree(self) -> int:
        """``deg(den) - deg(num)``; negative for an improper function."""
        if not np.any(self.num):
            return 10**6
        return (self.den.size - 1) - (self.num.size - 1)

    @property
    def is_proper(self) -> bool:
        return self.relative_degree >= 0

    @property
    def is_zero(self) -> bool:
        return not np.any(self.num)

    def poles(self) -> np.ndarray:
        """Roots of the denominator [rad/s]."""
        return np.roots(self.den) if self.den.size > 1 else np.zeros(0, complex)

    def zeros(self) -> np.ndarray:
        """Roots of the numerator [rad/s]."""
        return np.roots(self.num) if self.num.size > 1 and np.any(self.num) else np.zeros(0, complex)

    def is_stable(self, *, tol: float = 0.0) -> bool:
        """True when every pole has real part ``< -tol`` [rad/s]."""
        p = self.poles()
        return bool(np.all(p.real < -tol))

    def dc_gain(self) -> float:
        """Value at ``s = 0`` (``inf`` with a pole at the origin)."""
        n0 = self.num[-1]
        d0 = self.den[-1]
        if d0 == 0.0:
            return float("inf") if n0 != 0 else float("nan")
        return float(n0 / d0)

    # ----------------------------------------------------------------- evaluation
    def __call__(self, s: Any) -> np.ndarray:
        """Evaluate at complex ``s`` (array-like)."""
        s = np.asarray(s, dtype=complex)
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def freqresp(self, w: Any) -> np.ndarray:
        """Frequency response at angular frequencies ``w`` [rad/s]."""
        return self(1j * np.asarray(w, dtype=float))

    # ----------------------------------------------------------------- algebra
    def _cancel_origin(self) -> "Rational":
        num, den = self.num, self.den
        while num.size > 1 and den.size > 1 and num[-1] == 0.0 and den[-1] == 0.0:
            num, den = num[:-1], den[:-1]
        return Rational(num, den)

    def __mul__(self, other: "Rational | float") -> "Rational":
        if not isinstance(other, Rational):
            other = Rational.constant(other)
        return Rational(np.polymul(self.num, other.num), np.polymul(self.den, other.den))._cancel_origin()

    __rmul__ = __mul__

    def __neg__(self) -> "Rational":
        return Rational(-self.num, self.den)

    def __add__(self, other: "Rational | float") -> "Rational":
        if not isinstance(other, Rational):
            other = Rational.constant(other)
        num = np.polyadd(np.polymul(self.num, other.den), np.polymul(other.num, self.den))
        return Rational(num, np.polymul(self.den, other.den))._cancel_origin()

    __radd__ = __add__

    def __sub__(self, other: "Rational | float") -> "Rational":
        return self + (-other if isinstance(other, Rational) else -float(other))

    def __rsub__(self, other: float) -> "Rational":
        return (-self) + other

    def normalized(self) -> "Rational":
        """Scale so that the leading denominator coefficient is 1."""
        return Rational(self.num / self.den[0], self.den / self.den[0])

    # ----------------------------------------------------------------- conversion
    def to_dict(self) -> dict[str, list[float]]:
        """``{"num": [...], "den": [...]}`` in descending powers of s (file format)."""
        return {"num": [float(x) for x in self.num], "den": [float(x) for x in self.den]}

    def to_control(self) -> Any:
        """python-control ``TransferFunction`` of the same coefficients."""
        import control

        return control.tf(self.num, self.den)

    def __repr__(self) -> str:  # pragma: no cover - cosmetic
        return f"Rational(num={self.num.tolist()}, den={self.den.tolist()})"


def balanced_ss(g: Rational) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A balanced state-space realisation ``(A, B, C, D)`` of a proper ``g``.

    The controllable canonical form from :func:`scipy.signal.tf2ss` is rescaled by the
    diagonal similarity of :func:`scipy.linalg.matrix_balance`; companion forms of blocks
    with poles at 5000 rad/s next to slow poles are otherwise badly conditioned
    (DESIGN.md §2, numerics).

    Raises
    ------
    ValueError
        If ``g`` is improper.
    """
    # deferred: `import dualdob` (every command's start-up, --help too) must not load scipy
    import scipy.linalg
    import scipy.signal

    if not g.is_proper:
        raise ValueError(f"cannot realise an improper transfer function {g!r}")
    A, B, C, D = scipy.signal.tf2ss(g.num, g.den)
    if A.size:
        # Balance the system matrix [[A, B], [C, 0]] (as MATLAB's ssbal does), so that
        # states with an all-zero row in A (integrators) still get a finite scaling.
        n = A.shape[0]
        M = np.block([[A, B], [C, np.zeros((1, 1))]])
        _, (scale, _perm) = scipy.linalg.matrix_balance(M, permute=False, separate=True)
        scale = scale[:n] / scale[n]
        if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            return A, B, C, D
        T = np.diag(scale)
        Ti = np.diag(1.0 / scale)
        A, B, C = Ti @ A @ T, Ti @ B, C @ T
    return A, B, C, D


#: A pole this close to ``s = 0`` [rad/s] is an integrator, not a slow unstable pole.
ORIGIN_TOL = 1e-12


def unstable_poles(g: Rational, *, allow_origin: bool = False) -> np.ndarray:
    """The poles of ``g`` with a non-negative real part [rad/s].

    Parameters
    ----------
    g : Rational
    allow_origin : bool
        Leave out the poles at ``s = 0`` (within :data:`ORIGIN_TOL`): integrators.

    Examples
    --------
    >>> unstable_poles(Rational([1.0], [1.0, 0.0]), allow_origin=True).size
    0
    >>> unstable_poles(Rational([1.0], [1.0, -2.0])).real.tolist()
    [2.0]
    """
    p = g.poles()
    bad = p.real >= 0
    if allow_origin:
        bad &= np.abs(p) > ORIGIN_TOL
    return p[bad]


def parse_rational(obj: Any, *, where: str) -> Rational:
    """Build a :class:`Rational` from ``{"num": [...], "den": [...]}`` (file format).

    An optional key ``scale`` multiplies the numerator (the sensor scale factor of a
    normalised controller, DESIGN.md §3).

    Parameters
    ----------
    obj : mapping
        The parsed table.
    where : str
        Location used in error messages (e.g. ``"platform.toml: controllers.Cv"``).

    Raises
    ------
    ValueError
        With a message naming ``where`` and the expected form.
    """
    if not isinstance(obj, Mapping):
        raise ValueError(f"{where}: expected a table with 'num' and 'den' lists, got {type(obj).__name__}")
    missing = [k for k in ("num", "den") if k not in obj]
    if missing:
        raise ValueError(f"{where}: missing key '{missing[0]}' (expected 'num' and 'den' lists, descending powers of s)")
    coeffs = {}
    for key in ("num", "den"):
        val = obj[key]
        if not isinstance(val, Sequence) or isinstance(val, (str, bytes)) or len(val) == 0:
            raise ValueError(f"{where}.{key}: expected a non-empty list of numbers, got {val!r}")
        try:
            arr = np.array([float(x) for x in val])
        except (TypeError, ValueError):
            raise ValueError(f"{where}.{key}: expected numbers, got {val!r}") from None
        if isinstance(val[0], bool) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{where}.{key}: coefficients must be finite numbers, got {val!r}")
        coeffs[key] = arr
    scale = obj.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale == 0:
        raise ValueError(f"{where}.scale: expected a finite non-zero number, got {scale!r}")
    if not np.any(coeffs["den"]):
        raise ValueError(f"{where}.den: the denominator is identically zero")
    g = Rational(coeffs["num"] * float(scale), coeffs["den"])
    if not g.is_proper:
        raise ValueError(
            f"{where}: improper transfer function (numerator degree {g.num.size - 1} > denominator degree "
            f"{g.den.size - 1}); add poles so that it is proper"
        )
    return g
