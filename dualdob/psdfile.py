r"""Base-motion spectra (``--disturbance-psd FILE``): a CSV of ``freq_hz, psd`` with its unit.

File format (docs/jitter.md)::

    # dualdob-psd: quantity = base_rate, unit = (rad/s)^2/Hz
    # any further comment lines (source, date...) start with '#'
    freq_hz, psd
    1.0, 1e-5
    20.0, 1e-5

* The first non-blank line is the header comment ``# dualdob-psd: quantity = Q, unit = U``:
  ``Q`` is ``base_angle`` (the base's rotation angle ``theta_d``) or ``base_rate`` (its rate
  ``omega_d = d theta_d / dt``), and ``U`` one of the units of that quantity in
  :data:`UNITS` (``rad^2/Hz``, ``urad^2/Hz`` for an angle; ``(rad/s)^2/Hz``,
  ``(urad/s)^2/Hz``, ``(deg/s)^2/Hz`` for a rate).
* Then the column line ``freq_hz, psd`` and at least two rows of two numbers each: frequencies
  [Hz] strictly increasing and > 0, PSD values finite and > 0 (log-log interpolation needs them
  positive; write a small floor for a quiet band).
* The PSD is one-sided: ``integral S df`` over ``[0, inf)`` is the variance.

Between the rows the spectrum is interpolated linearly in ``(log f, log S)`` (a straight line
on the usual log-log plot, i.e. a power law between the points); outside the file's range it is
taken as zero, and a tuning band that the range does not cover is refused
(:meth:`DisturbancePSD.check_covers`). A base-rate PSD converts to the angle the loop rejects as
``S_theta(f) = S_omega(f) / (2 pi f)^2``.

Every problem is one :class:`~dualdob.errors.DualdobInputError` line naming the file, the line
and the fix.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import write_text_atomic
from .errors import DualdobInputError

__all__ = ["UNITS", "DISTURBANCES", "PSDFileError", "DisturbancePSD", "read_psd", "write_psd", "example_psd_path"]

#: ``quantity -> {unit: factor to rad^2/Hz or (rad/s)^2/Hz}``.
UNITS = {
    "base_angle": {"rad^2/Hz": 1.0, "urad^2/Hz": 1e-12},
    "base_rate": {"(rad/s)^2/Hz": 1.0, "(urad/s)^2/Hz": 1e-12, "(deg/s)^2/Hz": (math.pi / 180.0) ** 2},
    # sensor noise of an identification experiment's output (``dualdob excite --noise FILE``)
    "acceleration_noise": {"(rad/s^2)^2/Hz": 1.0},
    "velocity_noise": {"(rad/s)^2/Hz": 1.0, "(urad/s)^2/Hz": 1e-12},
}
#: The quantities a disturbance spectrum may be.
DISTURBANCES = ("base_angle", "base_rate")
_HEADER = re.compile(r"^#\s*dualdob-psd\s*:\s*(.*)$", re.I)


class PSDFileError(DualdobInputError):
    """A ``--disturbance-psd`` file that cannot be used."""


@dataclass(frozen=True)
class DisturbancePSD:
    """A one-sided base-motion spectrum.

    Attributes
    ----------
    freq_hz : ndarray
        Frequencies of the rows [Hz], increasing.
    psd : ndarray
        The PSD at ``freq_hz`` in SI units of ``quantity`` [rad^2/Hz or (rad/s)^2/Hz].
    quantity : str
        ``"base_angle"`` or ``"base_rate"``.
    source : str
        The file (for messages).
    """

    freq_hz: np.ndarray
    psd: np.ndarray
    quantity: str
    source: str = ""

    @property
    def range_hz(self) -> tuple[float, float]:
        """``(f_min, f_max)`` of the file [Hz]."""
        return float(self.freq_hz[0]), float(self.freq_hz[-1])

    def value(self, f_hz: Any) -> np.ndarray:
        """The PSD in its own quantity at ``f_hz`` (log-log interpolation, zero outside the range)."""
        f = np.asarray(f_hz, dtype=float)
        inside = (f >= self.freq_hz[0]) & (f <= self.freq_hz[-1])
        out = np.zeros_like(f)
        out[inside] = np.exp(np.interp(np.log(f[inside]), np.log(self.freq_hz), np.log(self.psd)))
        return out

    def angle_psd(self, f_hz: Any) -> np.ndarray:
        """One-sided PSD of the base angle ``S_theta_d`` [rad^2/Hz] at ``f_hz`` [Hz]."""
        f = np.asarray(f_hz, dtype=float)
        s = self.value(f)
        return s / (2.0 * np.pi * f) ** 2 if self.quantity == "base_rate" else s

    def check_covers(self, band_hz: tuple[float, float], option: str = "{band_hz}") -> None:
        """Refuse a band outside the file's frequency range.

        Raises
        ------
        PSDFileError
        """
        lo, hi = self.range_hz
        if band_hz[0] < lo * (1 - 1e-12) or band_hz[1] > hi * (1 + 1e-12):
            raise PSDFileError.on(
                None, f"{self.source}: the spectrum covers {lo:g}-{hi:g} Hz but {option} is {band_hz[0]:g}-{band_hz[1]:g} Hz; "
                f"extend the file's rows to cover the band or narrow {option}")

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "quantity": self.quantity, "range_hz": list(self.range_hz),
                "rows": len(self.freq_hz)}


def _example(quantities: tuple[str, ...]) -> str:
    q = quantities[-1]
    return f"'# dualdob-psd: quantity = {q}, unit = {next(iter(UNITS[q]))}'"


def _parse_header(text: str, src: str, lineno: int, quantities: tuple[str, ...] = DISTURBANCES) -> str:
    items = {}
    for part in text.split(","):
        if "=" not in part:
            raise PSDFileError(f"{src}:{lineno}: header item {part.strip()!r} is not 'key = value'; write "
                               f"{_example(quantities)}")
        k, v = part.split("=", 1)
        items[k.strip().lower()] = v.strip()
    q, u = items.get("quantity"), items.get("unit")
    if q not in quantities:
        raise PSDFileError(f"{src}:{lineno}: unknown quantity {q!r}; use {' or '.join(quantities)}")
    if u not in UNITS[q]:
        raise PSDFileError(f"{src}:{lineno}: unknown unit {u!r} for {q}; use one of {', '.join(UNITS[q])}")
    return f"{q}|{u}"


def read_psd(path: str | Path, *, option: str = "{disturbance_psd}",
             quantities: tuple[str, ...] = DISTURBANCES) -> DisturbancePSD:
    """Read a ``--disturbance-psd`` CSV file (format in the module docstring).

    Parameters
    ----------
    path : path-like
    option : str
        The option that named the file, for messages: a flag, or (the default) a field written
        ``{field}``, which the command line words with its flag (:meth:`dualdob.errors.DualdobInputError.on`).
    quantities : tuple of str
        The quantities accepted (keys of :data:`UNITS`; default the base motion).

    Returns
    -------
    DisturbancePSD
        Values converted to SI (rad^2/Hz or (rad/s)^2/Hz).

    Raises
    ------
    PSDFileError
        Missing header or unknown quantity/unit, not two columns, non-numeric, negative, zero or
        non-finite values, frequencies not increasing, fewer than two rows.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "base.csv"
    >>> write_psd(p, [1.0, 20.0], [1e-5, 1e-5], "base_rate", "(rad/s)^2/Hz")
    >>> s = read_psd(p)
    >>> s.quantity, s.range_hz, round(float(s.angle_psd(1.0) * (2 * np.pi) ** 2), 12)
    ('base_rate', (1.0, 20.0), 1e-05)
    """
    src = str(path)
    try:
        # utf-8-sig: a byte-order mark (spreadsheets on Windows write one) is not part of the header
        lines = Path(path).read_text(encoding="utf-8-sig").splitlines()
    except FileNotFoundError:
        raise PSDFileError.on(None, f"{src}: no such file; pass an existing CSV to {option}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PSDFileError.on(None, f"{src}: cannot read it as a text CSV ({exc}); {option} takes a CSV of freq_hz, psd") from None
    spec = None
    columns_seen = False
    f: list[float] = []
    s: list[float] = []
    for i, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        m = _HEADER.match(line)
        if m:
            spec = _parse_header(m.group(1), src, i, quantities)
            continue
        if line.startswith("#"):
            continue
        if spec is None:
            raise PSDFileError(f"{src}:{i}: missing header; start the file with {_example(quantities)}"
                               + (" (or base_angle, rad^2/Hz)" if quantities == DISTURBANCES else ""))
        cells = [c.strip() for c in line.split(",")]
        if not columns_seen:
            if [c.lower() for c in cells] != ["freq_hz", "psd"]:
                raise PSDFileError(f"{src}:{i}: expected the column line 'freq_hz, psd', got {line!r}")
            columns_seen = True
            continue
        if len(cells) != 2:
            raise PSDFileError(f"{src}:{i}: expected two columns (freq_hz, psd), got {len(cells)}: {line!r}")
        try:
            fi, si = float(cells[0]), float(cells[1])
        except ValueError:
            raise PSDFileError(f"{src}:{i}: not a number in {line!r}") from None
        if not (math.isfinite(fi) and fi > 0):
            raise PSDFileError(f"{src}:{i}: frequency {cells[0]} must be a finite number > 0 Hz")
        if not math.isfinite(si):
            raise PSDFileError(f"{src}:{i}: PSD value {cells[1]} is not finite")
        if si <= 0:
            raise PSDFileError(f"{src}:{i}: PSD value {cells[1]} must be > 0 (a PSD is not negative, and log-log "
                               f"interpolation needs it positive: write a small floor for a quiet band)")
        if f and fi <= f[-1]:
            raise PSDFileError(f"{src}:{i}: frequencies must increase, {fi:g} Hz follows {f[-1]:g} Hz")
        f.append(fi)
        s.append(si)
    if spec is None:
        raise PSDFileError(f"{src}: empty or no header; start the file with {_example(quantities)}")
    if len(f) < 2:
        raise PSDFileError(f"{src}: {len(f)} data row(s); a spectrum needs at least two (freq_hz, psd) rows")
    q, u = spec.split("|")
    return DisturbancePSD(np.array(f), np.array(s) * UNITS[q][u], q, src)


def write_psd(path: str | Path, freq_hz: Any, psd: Any, quantity: str, unit: str, *, comment: str = "") -> None:
    """Write a PSD file that :func:`read_psd` reads (atomically)."""

    if quantity not in UNITS or unit not in UNITS[quantity]:
        raise PSDFileError(f"unknown quantity/unit {quantity!r}/{unit!r}")
    rows = "".join(f"{float(a):.10g}, {float(b):.10g}\n" for a, b in zip(freq_hz, psd))
    extra = "".join(f"# {c}\n" for c in comment.splitlines() if c)
    write_text_atomic(path, f"# dualdob-psd: quantity = {quantity}, unit = {unit}\n{extra}freq_hz, psd\n{rows}")


def example_psd_path() -> Path:
    """The bundled example spectrum ``data/base_rate_flat_1-20Hz.csv``.

    A flat base-rate PSD of 1e-4 (rad/s)^2/Hz over 1-20 Hz (2.5 deg/s RMS base rate, 1.6 mrad
    RMS base angle): the order of a vehicle-mounted sight on rough ground; an assumption.
    """

    return Path(str(resources.files("dualdob.data").joinpath("base_rate_flat_1-20Hz.csv")))
