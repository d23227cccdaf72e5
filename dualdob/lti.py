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

import re
from dataclasses import dataclass
from math import factorial
from typing import Any, Mapping, Sequence

import numpy as np
import scipy.linalg

__all__ = ["Rational", "balanced_ss", "parse_rational", "parse_expression", "unstable_poles", "ORIGIN_TOL", "pade_delay"]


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
    # scipy.signal is heavy (HEAVY_IMPORTS): excite uses this module without it
    from scipy.signal import tf2ss

    if not g.is_proper:
        raise ValueError(f"cannot realise an improper transfer function {g!r}")
    A, B, C, D = tf2ss(g.num, g.den)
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


def pade_delay(delay_s: float, order: int) -> Rational:
    """The ``(order, order)`` Padé approximant of ``exp(-s delay_s)`` (1 when no delay).

    ``N(s) = sum_k c_k (-s tau)^k``, ``D(s) = sum_k c_k (s tau)^k`` with
    ``c_k = (2n - k)! n! / ((2n)! k! (n - k)!)`` (what ``control.pade`` gives, tested).

    Examples
    --------
    >>> g = pade_delay(1e-3, 4)
    >>> bool(abs(g(1j * 100.0) - np.exp(-1j * 0.1)) < 1e-12)
    True
    """
    if delay_s <= 0.0 or order <= 0:
        return Rational.constant(1.0)
    n = int(order)
    c = np.array([factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
                  for k in range(n + 1)])
    k = np.arange(n + 1)
    num = (c * (-delay_s) ** k)[::-1]
    den = (c * delay_s ** k)[::-1]
    return Rational(num / den[0], den / den[0])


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
    """Build a proper :class:`Rational` from a table or an expression in ``s``.

    Two spellings, one parser (files and command line alike):

    * a table ``{"num": [...], "den": [...]}`` (file format), coefficients in descending
      powers of s; an optional key ``scale`` multiplies the numerator (the sensor scale factor
      of a normalised controller, DESIGN.md §3);
    * a string: an expression in the Laplace variable ``s`` with numbers, ``+ - * /``,
      ``^`` (whole powers), parentheses and implicit products, e.g.
      ``"107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))"``; a bracketed list is a
      polynomial in descending powers of s, so ``"[0.1, 0.5] / [1, 1]"`` is num/den lists.

    Parameters
    ----------
    obj : mapping or str
        The parsed table, or the expression.
    where : str
        Location used in error messages (e.g. ``"platform.toml: controllers.Cv"``, ``"--ca"``).

    Raises
    ------
    ValueError
        With a message naming ``where`` and the expected form.

    Examples
    --------
    >>> g = parse_rational("5 (3.8 s + 1)/(s + 1)", where="--cp")
    >>> g.num.tolist(), g.den.tolist()
    ([19.0, 5.0], [1.0, 1.0])
    >>> parse_rational("[0.1, 0.5] / [1, 1]", where="--cv").num.tolist()
    [0.1, 0.5]
    """
    if isinstance(obj, str):
        g = parse_expression(obj, where=where)
        _check_proper(g, where)
        return g
    if not isinstance(obj, Mapping):
        raise ValueError(f"{where}: expected a table with 'num' and 'den' lists or an expression in s "
                         f"such as {_EXPR_EXAMPLE!r}, got {type(obj).__name__}")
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
    _check_proper(g, where)
    return g


def _check_proper(g: Rational, where: str) -> None:
    if not g.is_proper:
        raise ValueError(
            f"{where}: improper transfer function (numerator degree {g.num.size - 1} > denominator degree "
            f"{g.den.size - 1}); add poles so that it is proper"
        )


# ---------------------------------------------------------------------------- expressions
_EXPR_EXAMPLE = "107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))"
_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<op>[-+*/^()\[\],])|(?P<s>s)(?![A-Za-z_]))")


def _tokens(text: str, where: str) -> list[tuple[str, str, int]]:
    out, i = [], 0
    while i < len(text):
        if text[i:].strip() == "":
            break
        m = _TOKEN.match(text, i)
        if m is None:
            j = len(text) - len(text[i:].lstrip())
            raise ValueError(f"{where}: cannot read {text[j:j + 12]!r} at character {j + 1} of {text!r}; write an "
                             f"expression in s such as {_EXPR_EXAMPLE!r} or num/den lists '[0.1, 0.5] / [1, 1]'")
        kind = m.lastgroup or ""
        out.append((kind, m.group(kind), m.start(kind)))
        i = m.end()
    out.append(("end", "", len(text)))
    return out


class _Parser:
    """Recursive descent over ``expr := term (('+'|'-') term)*``, ``term := unary (('*'|'/'|
    juxtaposition) unary)*``, ``unary := ('+'|'-') unary | power``, ``power := atom ('^' int)?``,
    ``atom := number | s | '(' expr ')' | '[' number (',' number)* ']'``."""

    def __init__(self, text: str, where: str) -> None:
        self.text, self.where = text, where
        self.toks = _tokens(text, where)
        self.i = 0

    def fail(self, expected: str) -> ValueError:
        kind, val, pos = self.toks[self.i]
        got = "the end" if kind == "end" else repr(val)
        return ValueError(f"{self.where}: expected {expected} at character {pos + 1} of {self.text!r}, found {got}; "
                          f"write e.g. {_EXPR_EXAMPLE!r} or '[0.1, 0.5] / [1, 1]'")

    def peek(self) -> tuple[str, str]:
        return self.toks[self.i][0], self.toks[self.i][1]

    def take(self, val: str) -> bool:
        if self.toks[self.i][1] == val and self.toks[self.i][0] == "op":
            self.i += 1
            return True
        return False

    def parse(self) -> Rational:
        if self.peek()[0] == "end":
            raise self.fail("a transfer function")
        g = self.expr()
        if self.peek()[0] != "end":
            raise self.fail("an operator or the end")
        return g

    def expr(self) -> Rational:
        g = self.term()
        while True:
            if self.take("+"):
                g = g + self.term()
            elif self.take("-"):
                g = g - self.term()
            else:
                return g

    def term(self) -> Rational:
        g = self.unary()
        while True:
            kind, val = self.peek()
            if self.take("*"):
                g = g * self.unary()
            elif self.take("/"):
                pos = self.toks[self.i][2]
                h = self.unary()
                if h.is_zero:
                    raise ValueError(f"{self.where}: division by zero at character {pos + 1} of {self.text!r}")
                g = Rational(np.polymul(g.num, h.den), np.polymul(g.den, h.num))._cancel_origin()
            elif kind in ("num", "s") or (kind == "op" and val in "(["):
                g = g * self.unary()       # juxtaposition: "107 (0.0003 s + 1)"
            else:
                return g

    def unary(self) -> Rational:
        if self.take("-"):
            return -self.unary()
        if self.take("+"):
            return self.unary()
        return self.power()

    def power(self) -> Rational:
        g = self.atom()
        if self.take("^"):
            kind, val = self.peek()
            if kind != "num" or not val.isdigit():
                raise self.fail("a whole power such as 2")
            self.i += 1
            out = Rational.constant(1.0)
            for _ in range(int(val)):
                out = out * g
            return out
        return g

    def atom(self) -> Rational:
        kind, val = self.peek()
        if kind == "num":
            self.i += 1
            return Rational.constant(float(val))
        if kind == "s":
            self.i += 1
            return Rational.s()
        if self.take("("):
            g = self.expr()
            if not self.take(")"):
                raise self.fail("')'")
            return g
        if self.take("["):
            coeffs = [self.signed_number()]
            while self.take(","):
                coeffs.append(self.signed_number())
            if not self.take("]"):
                raise self.fail("',' or ']'")
            return Rational(np.array(coeffs), np.ones(1))
        raise self.fail("a number, s, '(' or '['")

    def signed_number(self) -> float:
        sign = -1.0 if self.take("-") else 1.0
        if sign > 0:
            self.take("+")
        kind, val = self.peek()
        if kind != "num":
            raise self.fail("a number")
        self.i += 1
        return sign * float(val)


def parse_expression(text: str, *, where: str) -> Rational:
    """A :class:`Rational` from an expression in ``s`` (see :func:`parse_rational`), proper or not.

    Raises
    ------
    ValueError
        Unreadable text (naming the character), division by zero, an identically zero
        denominator, or non-finite coefficients.

    Examples
    --------
    >>> parse_expression("2000 * 0.5 (0.2 s + 1)/(s + 1)", where="--cv").num.tolist()
    [200.0, 1000.0]
    >>> parse_expression("1/(s (0.0006 s + 1)(0.003 s + 1))", where="Gp").den.tolist()
    [1.8e-06, 0.0036, 1.0, 0.0]
    """
    try:
        g = _Parser(str(text), where).parse()
    except (FloatingPointError, OverflowError):
        raise ValueError(f"{where}: coefficients of {text!r} are not finite") from None
    except ValueError as exc:
        if str(exc).startswith(where):
            raise
        raise ValueError(f"{where}: {exc} in {text!r}") from None
    return g
