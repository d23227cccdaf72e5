"""The files an excitation travels in: CSV and MAT for a rig's player, a C header for firmware,
and a sweep-file skeleton that ``dualdob identify`` reads back with the response.

Every writer writes atomically (:mod:`dualdob.atomic`): an interrupted run leaves no partial file.
"""

from __future__ import annotations

import json
import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import scipy.io

from dualdob.atomic import atomic_path, write_text_atomic
from dualdob.sweepfile import EXPERIMENTS, Experiment, SweepFile, write_sweep

from .design import MULTISINE_KINDS, Excitation

__all__ = ["CSV_PEAK_DIGITS", "CSV_TIME_DECIMALS", "csv_decimals", "fixed_decimal_text", "write_csv",
           "write_mat", "c_header", "write_header", "skeleton", "write_skeleton", "int16_codes"]


#: Significant digits of the CSV's samples relative to the peak: ``x`` is written with a fixed
#: number of decimals, so that its resolution is ``10^-CSV_PEAK_DIGITS`` of the peak or finer
#: (1e-9: 100x below the step of a 24-bit DAC, 2^-23 = 1.2e-7 of full scale).
CSV_PEAK_DIGITS = 9
#: Decimals of the CSV's time column [s]: 1 ns, so ``round(t fs)`` gives the sample index back
#: exactly for any rate up to far above a rig's (an error of 5e-10 s is 5e-4 of a sample at 1 MHz).
CSV_TIME_DECIMALS = 9
_CSV_BLOCK = 1 << 16
#: ASCII codes of "0000" ... "9999" (read-only), and the powers of ten up to 10^16.
_FOUR_DIGITS = np.array([list(f"{i:04d}".encode("ascii")) for i in range(10_000)], np.uint8)
_FOUR_DIGITS.setflags(write=False)
#: The same four-character groups, each as one 32-bit word (a gather of words instead of byte rows).
_FOUR_DIGIT_WORDS = _FOUR_DIGITS.view(np.uint32).ravel()
_POW10 = 10 ** np.arange(17, dtype=np.int64)
_POW10.setflags(write=False)


def csv_decimals(peak: float) -> int:
    """Decimals of the CSV's ``x`` column for a signal of peak ``peak``: the fewest that resolve
    ``10^-CSV_PEAK_DIGITS`` of the peak (at least 0).

    Examples
    --------
    >>> csv_decimals(1.0), csv_decimals(12.0), csv_decimals(0.05)
    (9, 8, 11)
    """
    return max(0, CSV_PEAK_DIGITS - math.floor(math.log10(peak)))


def fixed_decimal_text(v: np.ndarray, decimals: int) -> tuple[np.ndarray, np.ndarray]:
    """``"%.<decimals>f" % v`` of every value, as ASCII codes in a matrix and the mask of its
    characters (right-aligned; ``codes[mask]`` read row by row is the text).

    The rounding is Python's: the correctly rounded decimal of each double, half to even on an
    exact tie. ``rint(v 10^d)`` gives it except within the product's rounding error of a half
    (the product errs by at most half an ulp, 1e-6 of the last digit for ``|v 10^d| < 2^33``);
    those few values are rounded exactly through :class:`fractions.Fraction`.

    Parameters
    ----------
    v : ndarray of float, shape (n,)
        Finite values with ``|v| 10^decimals < 2^52``.
    decimals : int
        Digits after the point (0: no point, as ``"%.0f"``).

    Returns
    -------
    codes : ndarray of uint8, shape (n, width)
    mask : ndarray of bool, shape (n, width)

    Examples
    --------
    >>> c, m = fixed_decimal_text(np.array([-0.25, 12.5, 2.675]), 2)
    >>> [bytes(r[k]).decode() for r, k in zip(c, m)]
    ['-0.25', '12.50', '2.67']
    """
    v = np.asarray(v, float)
    y = v * 10.0 ** decimals
    if v.size and not (np.all(np.isfinite(y)) and np.max(np.abs(y)) < 2.0 ** 52):
        raise ValueError(f"fixed_decimal_text: values must be finite with |v| 10^{decimals} < 2^52")
    r = np.rint(y)
    near = np.abs(np.abs(y - np.floor(y)) - 0.5) < 1e-4 * np.maximum(1.0, np.abs(y) * 2.0 ** -33)
    for i in np.flatnonzero(near):
        # round() of a Fraction is exact and rounds half to even, as "%.*f" does
        r[i] = round(Fraction(float(v[i])) * 10 ** decimals)
    a = np.abs(r).astype(np.int64)
    # integer digits: 1 + the number of powers 10, 100, ... not above the integer part
    nd = np.searchsorted(_POW10[1:], a // 10 ** decimals, side="right") + 1
    wi = int(nd.max()) if v.size else 1
    digits = _digits(a, wi + decimals)
    neg = np.signbit(v)
    width = 1 + wi + (1 + decimals if decimals else 0)
    codes = np.empty((v.size, width), np.uint8)
    mask = np.ones((v.size, width), bool)
    codes[:, 0], mask[:, 0] = ord("-"), neg
    codes[:, 1:1 + wi] = digits[:, :wi]
    mask[:, 1:1 + wi] = np.arange(wi - 1, -1, -1) < nd[:, None]
    if decimals:
        codes[:, 1 + wi] = ord(".")
        codes[:, 2 + wi:] = digits[:, wi:]
    return codes, mask


def _digits(a: np.ndarray, n: int) -> np.ndarray:
    """The last ``n`` decimal digits of the integers ``a`` >= 0 as ASCII codes, shape ``(len(a), n)``
    (four at a time from a table: about 8x faster than one division per digit; each group of four
    is moved as one 32-bit word, 2.5x faster than as four bytes, and viewed back as bytes)."""
    groups = -(-n // 4)
    out = np.empty((a.size, groups), np.uint32)
    q = a
    for g in range(groups - 1, -1, -1):
        q, rem = np.divmod(q, 10_000)
        out[:, g] = _FOUR_DIGIT_WORDS[rem]
    return out.view(np.uint8)[:, 4 * groups - n:]


def write_csv(path: str | Path, e: Excitation, unit: str) -> None:
    """Columns ``t_s`` [s] and ``x_<unit>`` of the whole signal (all periods), one row per sample.

    ``t`` with :data:`CSV_TIME_DECIMALS` decimals, ``x`` with :func:`csv_decimals` of the peak
    (each value is the correctly rounded decimal of the sample: a reader gets it back to within
    half the last decimal). The rows are built as byte matrices by :func:`fixed_decimal_text`
    (vectorised, instead of formatting each row in Python).
    """
    name = re.sub(r"[^A-Za-z0-9]+", "_", unit).strip("_") or "1"
    n, d = e.x.size, csv_decimals(e.peak)
    # a periodic signal is x repeated: the text of its samples is x's, built once (one block at a
    # time for a signal played once, which may be long)
    xtext = fixed_decimal_text(e.x, d) if e.periods > 1 else None
    with atomic_path(path, suffix=".csv") as tmp, open(tmp, "wb") as fh:
        fh.write(f"t_s,x_{name}\n".encode("ascii"))
        for start in range(0, n * e.periods, _CSV_BLOCK):
            i = np.arange(start, min(start + _CSV_BLOCK, n * e.periods))
            tc, tm = fixed_decimal_text(i / e.fs_hz, CSV_TIME_DECIMALS)
            k = i % n
            xc, xm = fixed_decimal_text(e.x[k], d) if xtext is None else (xtext[0][k], xtext[1][k])
            wt, wx = tc.shape[1], xc.shape[1]
            row = np.empty((i.size, wt + wx + 2), np.uint8)
            keep = np.ones(row.shape, bool)
            row[:, :wt], keep[:, :wt] = tc, tm
            row[:, wt] = ord(",")
            row[:, wt + 1:-1], keep[:, wt + 1:-1] = xc, xm
            row[:, -1] = ord("\n")
            fh.write(row[keep].tobytes())


def write_mat(path: str | Path, e: Excitation, unit: str) -> None:
    """MATLAB v5 file: ``x`` (one period or the whole signal), ``signal`` (what to play), ``fs``,
    ``periods``, and for multisines ``period_samples``, ``excited_bins``, ``freq_hz``,
    ``amplitudes``, ``phases`` (of ``A cos(2 pi f t + phi)``); ``unit``, ``kind``, ``description``."""
    d: dict[str, object] = {"x": e.x, "signal": e.signal, "fs": e.fs_hz, "periods": float(e.periods), "unit": unit,
                            "kind": e.kind, "description": json.dumps(e.to_json())}
    if e.grid is not None:
        d.update(period_samples=float(e.grid.period_samples), excited_bins=e.grid.bins.astype(float),
                 freq_hz=e.grid.freq_hz, amplitudes=e.amplitudes, phases=e.phases)
    if e.steps is not None:
        d.update(step_freq=e.steps.freq_hz, step_start=e.steps.start.astype(float), step_stop=e.steps.stop.astype(float))
    with atomic_path(path, suffix=".mat") as tmp:
        scipy.io.savemat(tmp, d)


def int16_codes(x: np.ndarray, full_scale: float) -> np.ndarray:
    """``round(32767 x / full_scale)`` as int16 (the peak maps to +-32767, symmetric).

    Examples
    --------
    >>> int16_codes(np.array([1.0, -0.5, 0.0]), 1.0).tolist()
    [32767, -16384, 0]
    """
    q = np.round(np.asarray(x, float) / full_scale * 32767.0)
    return np.clip(q, -32767, 32767).astype(np.int16)


def _c_name(name: str) -> str:
    n = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return n if re.match(r"[A-Za-z_]", n) else f"x_{n}"


def c_header(e: Excitation, unit: str, *, name: str = "dualdob_excitation", version: str = "") -> str:
    """A C99 header with the samples the firmware plays (one period of a multisine, the whole
    stepped sine or chirp) as ``float`` and as ``int16_t`` codes of full scale ``PEAK``.

    Declares ``static const`` arrays, so several ``.c`` files may include it; macros
    ``<NAME>_LENGTH`` [samples], ``<NAME>_FS_HZ``, ``<NAME>_PERIODS`` (repeats to play),
    ``<NAME>_PEAK`` (the input unit per full-scale int16 code 32767).
    """
    n = _c_name(name)
    N = n.upper()
    x = np.asarray(e.x, float)
    q = int16_codes(x, e.peak)

    def rows(vals: list[float] | list[int], fmt: str) -> str:
        # one % template per block of whole rows of 8: several times faster than a format call per value
        n = len(vals)
        full = n - n % 8
        row = "    " + ", ".join([fmt] * 8) + ",\n"
        text = (row * (full // 8)) % tuple(vals[:full])
        if n > full:
            text += "    " + ", ".join([fmt] * (n - full)) % tuple(vals[full:]) + ",\n"
        return text.rstrip("\n")

    # 9 significant digits read back as the same float32 (IEEE 754: 9 digits round-trip any binary32)
    f32 = rows(x.astype(np.float32).astype(float).tolist(), "%#.9gf")   # "#": a point even in 1.00000000f
    i16 = rows(q.tolist(), "%d")
    desc = e.to_json()
    lines = "\n".join(f" *   {k}: {v}" for k, v in desc.items() if k not in ("notes",) and not isinstance(v, list))
    return f"""/* {n}.h: excitation written by dualdob {version} (dualdob excite).
 *
{lines}
 *   unit: {unit}
 *
 * {N}_F32[i] is sample i in {unit}; {N}_I16[i] = round(32767 x / {N}_PEAK), so a DAC of full scale
 * +-{N}_PEAK {unit} plays it. Play the {N}_LENGTH samples at {N}_FS_HZ, {N}_PERIODS times
 * ({"periodic: start again at sample 0" if e.kind in MULTISINE_KINDS else "once"}).
 */
#ifndef {N}_H
#define {N}_H

#include <stdint.h>

#define {N}_LENGTH {x.size}u
#define {N}_FS_HZ {e.fs_hz!r}f
#define {N}_PERIODS {e.periods}u
#define {N}_PEAK {float(np.float32(e.peak))!r}f

static const float {N}_F32[{N}_LENGTH] = {{
{f32}
}};

static const int16_t {N}_I16[{N}_LENGTH] = {{
{i16}
}};

#endif /* {N}_H */
"""


def write_header(path: str | Path, e: Excitation, unit: str, *, version: str = "") -> None:
    """:func:`c_header` named after the file's stem, written atomically."""
    write_text_atomic(path, c_header(e, unit, name=Path(path).stem, version=version))


def skeleton(e: Excitation, experiment: str) -> SweepFile:
    """The sweep file of the designed experiment: input, fs, period and excited bins (multisine)
    or step windows (stepped sine), no output."""
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {', '.join(EXPERIMENTS)}")
    kind = "multisine" if e.kind in MULTISINE_KINDS else e.kind
    st = e.steps
    ex = Experiment(name=experiment, fs_hz=e.fs_hz, excitation=kind, input=e.signal, output=None,
                    input_units=EXPERIMENTS[experiment][1], output_units=EXPERIMENTS[experiment][3],
                    step_freq=None if st is None else st.freq_hz, step_start=None if st is None else st.start,
                    step_stop=None if st is None else st.stop,
                    period_samples=None if e.grid is None else e.grid.period_samples,
                    excited_bins=None if e.grid is None else e.grid.bins)
    return SweepFile({experiment: ex})


def write_skeleton(path: str | Path, e: Excitation, experiment: str) -> None:
    """:func:`skeleton` written as a ``dualdob.sweep`` HDF5 file."""
    write_sweep(path, skeleton(e, experiment))


