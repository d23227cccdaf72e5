"""The one parser of frequencies, times and bands given on the command line.

Every option that takes a frequency, a time or a band goes through this module, so they all
accept the same spellings:

========== ============================================ ======================
kind       accepted                                     value
========== ============================================ ======================
frequency  ``20``, ``20Hz``, ``0.5kHz``, ``500mHz``     Hz (a bare number: Hz)
time       ``0.00035``, ``0.35ms``, ``350us``, ``1s``   s (a bare number: s)
band       ``1-20Hz``, ``1Hz-20Hz``, ``0.5-2kHz``,      (low, high) in Hz
           ``500Hz-2kHz``, ``1..20``, ``1 to 20 Hz``
========== ============================================ ======================

Transfer functions (``--ca``, ``--ga``, ...) are read by the one rational parser of the files,
:func:`dualdob.lti.parse_rational`, through :func:`parse_transfer`: an expression in ``s``
(``"107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))"``) or num/den lists (``"[0.1, 0.5] / [1, 1]"``).

A unit written once after the band applies to both ends (``0.5-2kHz`` is 500-2000 Hz); a unit
on each end applies to that end. Units are SI: ``Hz``, ``kHz``, ``mHz`` (millihertz), ``MHz``;
``s``, ``ms``, ``us`` (or ``µs``), ``ns``. Letter case is ignored except for ``mHz``/``MHz``.

Errors are :class:`~dualdob.errors.SpecificationError` naming the option, the text and an
example of what is accepted.

Examples
--------
>>> parse_band("1Hz-20Hz", "--band")
(1.0, 20.0)
>>> parse_band("0.5-2kHz", "--band")
(500.0, 2000.0)
>>> parse_quantity("0.35ms", "time", "--fix-ta")
0.00035
"""

from __future__ import annotations

import math
import re
from decimal import Decimal
from typing import Any

import numpy as np

from dualdob.errors import SpecificationError
from dualdob.lti import parse_rational

__all__ = ["parse_quantity", "parse_band", "parse_freqs", "parse_transfer"]

# Units as powers of ten, applied in decimal so that "0.35ms" is exactly the float 0.00035.
_FREQ_UNITS = {"hz": 0, "khz": 3}
_TIME_UNITS = {"s": 0, "ms": -3, "us": -6, "µs": -6, "ns": -9}
_EXAMPLES = {"frequency": "20Hz or 0.5kHz", "time": "0.35ms or 0.00035 (s)"}
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_ONE = re.compile(rf"\s*({_NUMBER})\s*([A-Za-zµ]*)\s*")
_BAND = re.compile(rf"\s*({_NUMBER})\s*([A-Za-zµ]*)\s*(?:-|\.\.|:|to)\s*({_NUMBER})\s*([A-Za-zµ]*)\s*")


def _scale(unit: str, kind: str) -> int | None:
    if unit == "":
        return 0
    if kind == "frequency":
        if unit == "mHz":
            return -3
        if unit == "MHz":
            return 6
        return _FREQ_UNITS.get(unit.lower())
    return _TIME_UNITS.get(unit if unit.startswith("µ") else unit.lower())


def _value(number: str, exponent: int) -> float:
    return float(Decimal(number).scaleb(exponent))


def _unit_error(option: str, text: str, unit: str, kind: str) -> SpecificationError:
    known = "Hz, kHz, mHz, MHz" if kind == "frequency" else "s, ms, us, ns"
    return SpecificationError(f"{option}: unknown unit {unit!r} in {text!r}; use one of {known} "
                              f"(e.g. {_EXAMPLES[kind]})")


def parse_quantity(text: str, kind: str, option: str, *, allow_zero: bool = False) -> float:
    """Parse one frequency [Hz] or time [s] with an optional SI unit.

    Parameters
    ----------
    text : str
        E.g. ``"0.35ms"``, ``"20Hz"``, ``"0.00035"`` (a bare number is in Hz or s).
    kind : {"frequency", "time"}
    option : str
        The option's name, used in error messages (e.g. ``"--fix-ta"``).
    allow_zero : bool
        Accept 0 (e.g. a time constant fixed to zero).

    Returns
    -------
    float
        The value in Hz (frequency) or s (time), finite and > 0 (or >= 0 with ``allow_zero``).

    Raises
    ------
    SpecificationError
        Not a number with a known unit, negative, zero (unless allowed) or non-finite.

    Examples
    --------
    >>> parse_quantity("0.5kHz", "frequency", "--freqs")
    500.0
    >>> parse_quantity("350us", "time", "--fix-ta")
    0.00035
    """
    if kind not in _EXAMPLES:
        raise ValueError(f"kind must be 'frequency' or 'time', got {kind!r}")
    m = _ONE.fullmatch(str(text))
    if not m:
        raise SpecificationError(f"{option}: {text!r} is not a number with a unit, e.g. {_EXAMPLES[kind]}")
    scale = _scale(m.group(2), kind)
    if scale is None:
        raise _unit_error(option, text, m.group(2), kind)
    value = _value(m.group(1), scale)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise SpecificationError(f"{option}: {text!r} must be finite and {need}, e.g. {_EXAMPLES[kind]}")
    return value


def parse_band(text: str, option: str) -> tuple[float, float]:
    """Parse a frequency band ``LOW-HIGH`` [Hz] (see the module docstring for the spellings).

    Parameters
    ----------
    text : str
        E.g. ``"1-20Hz"``, ``"1Hz-20Hz"``, ``"0.5-2kHz"``.
    option : str
        The option's name for error messages.

    Returns
    -------
    (float, float)
        ``(low, high)`` in Hz with ``0 < low < high``, both finite.

    Raises
    ------
    SpecificationError

    Examples
    --------
    >>> parse_band("500Hz-2kHz", "--band")
    (500.0, 2000.0)
    >>> parse_band("1 to 20 Hz", "--band")
    (1.0, 20.0)
    """
    m = _BAND.fullmatch(str(text))
    if not m:
        raise SpecificationError(f"{option}: {text!r} is not a band LOW-HIGH, e.g. 1-20Hz or 0.5-2kHz")
    u_lo, u_hi = m.group(2), m.group(4)
    if u_lo == "" and u_hi != "":
        u_lo = u_hi                      # "0.5-2kHz": one unit for both ends
    s_lo, s_hi = _scale(u_lo, "frequency"), _scale(u_hi, "frequency")
    if s_lo is None:
        raise _unit_error(option, text, u_lo, "frequency")
    if s_hi is None:
        raise _unit_error(option, text, u_hi, "frequency")
    lo, hi = _value(m.group(1), s_lo), _value(m.group(3), s_hi)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0:
        raise SpecificationError(f"{option}: band {text!r} must have finite ends with low > 0 Hz, e.g. 1-20Hz")
    if hi <= lo:
        raise SpecificationError(f"{option}: band {text!r} is reversed or empty; give LOW-HIGH, e.g. 1-20Hz")
    return lo, hi


def parse_freqs(text: str, option: str = "--freqs") -> np.ndarray:
    """Parse a comma-separated list of frequencies (``"1,2,3,10Hz"``) into an array [Hz].

    A unit on the last item applies to the items without one.

    Raises
    ------
    SpecificationError

    Examples
    --------
    >>> parse_freqs("1,2,3,10").tolist()
    [1.0, 2.0, 3.0, 10.0]
    >>> parse_freqs("0.5,1kHz").tolist()
    [500.0, 1000.0]
    """
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    if not parts:
        raise SpecificationError(f"{option}: empty list; pass comma-separated frequencies, e.g. 1,2,3,10Hz")
    tail = _ONE.fullmatch(parts[-1])
    unit = tail.group(2) if tail else ""
    vals = []
    for p in parts:
        m = _ONE.fullmatch(p)
        q = p if (m is None or m.group(2) or not unit) else p + unit
        vals.append(parse_quantity(q, "frequency", option))
    return np.array(vals)


def parse_transfer(text: str, option: str) -> Any:
    """A proper transfer function given on the command line (:func:`dualdob.lti.parse_rational`).

    Raises
    ------
    SpecificationError
        Naming the option, where the text stops making sense, and an example.

    Examples
    --------
    >>> parse_transfer("5 (3.8 s + 1)/(s + 1)", "--cp").num.tolist()
    [19.0, 5.0]
    """
    try:
        return parse_rational(str(text), where=option)
    except ValueError as exc:
        raise SpecificationError(str(exc)) from None
