"""The delimited numeric text table that the CSV/ASCII readers and the step-table reader share.

Format: one record per line; fields separated by commas, semicolons, tabs or runs of blanks
(detected from the first data line); lines starting with ``#`` or ``%`` and blank lines are
ignored; one optional header line of column names. Every error names the file and, where it
applies, the line and column, and raises :class:`SweepFileError`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from dualdob.errors import SweepFileError

__all__ = ["TextTable", "read_table"]

_NUM = re.compile(r"^[+-]?(\d+\.?\d*([eEdD][+-]?\d+)?|\.\d+([eEdD][+-]?\d+)?|nan|inf|infinity)$", re.I)


class TextTable:
    """A parsed numeric table: ``data`` (rows x columns) and the optional ``header``."""

    def __init__(self, data: np.ndarray, header: list[str] | None, source: str) -> None:
        self.data = data
        self.header = header
        self.source = source


def _split(line: str, delim: str | None) -> list[str]:
    parts = line.split(delim) if delim else line.split()
    parts = [p.strip() for p in parts]
    if delim and parts and parts[-1] == "":
        parts = parts[:-1]          # trailing delimiter
    return parts


def read_table(path: str | Path, *, min_columns: int = 1, max_bytes: int = 2_000_000_000) -> TextTable:
    """Read a delimited numeric text table (module docstring).

    Raises
    ------
    SweepFileError
        Missing or unreadable file, not text, ragged rows, non-numeric or non-finite fields,
        no data rows, fewer than ``min_columns`` columns.
    """
    src = str(path)
    p = Path(path)
    if not p.is_file():
        raise SweepFileError(f"{src}: file not found")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SweepFileError(f"{src}: cannot read file ({exc.strerror or exc})") from None
    if b"\x00" in raw[:4096] or raw[:8] == b"\x89HDF\r\n\x1a\n":
        raise SweepFileError(f"{src}: binary file, not a text table (an HDF5 sweep file needs the .h5 suffix)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        try:
            text = raw.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes everything
            raise SweepFileError(f"{src}: not a text file") from None
    lines = [(i + 1, ln.strip()) for i, ln in enumerate(text.splitlines())]
    lines = [(i, ln) for i, ln in lines if ln and not ln.startswith(("#", "%"))]
    if not lines:
        raise SweepFileError(f"{src}: no data rows (only blank or comment lines)")
    first = lines[0][1]
    delim = "," if "," in first else (";" if ";" in first else ("\t" if "\t" in first.strip("\t") else None))
    header = None
    if not all(_NUM.match(c) for c in _split(first, delim) if c != ""):
        header = _split(first, delim)
        lines = lines[1:]
        if not lines:
            raise SweepFileError(f"{src}: a header line but no data rows")
    ncol = None
    rows: list[list[float]] = []
    for lineno, ln in lines:
        cells = _split(ln, delim)
        if ncol is None:
            ncol = len(cells)
            if ncol < min_columns:
                raise SweepFileError(f"{src}: line {lineno}: {ncol} column(s), expected at least {min_columns}")
        elif len(cells) != ncol:
            raise SweepFileError(f"{src}: line {lineno}: {len(cells)} fields, but the first data row has {ncol}; "
                                 "every row must have the same columns")
        vals = []
        for j, c in enumerate(cells):
            if not _NUM.match(c):
                if _NUM.match(c.replace(",", ".", 1)):
                    raise SweepFileError(f"{src}: line {lineno}, column {j}: {c[:30]!r} has a decimal comma; write "
                                         f"decimal points ({c.replace(',', '.', 1)[:30]!r}), e.g. export the CSV with "
                                         "'.' as the decimal separator (fields may stay separated by ';')")
                raise SweepFileError(f"{src}: line {lineno}, column {j}: {c[:30]!r} is not a number")
            v = float(c.replace("d", "e").replace("D", "e"))
            if not math.isfinite(v):
                raise SweepFileError(f"{src}: line {lineno}, column {j}: non-finite value {c!r} (NaN or Inf); "
                                     "remove or repair that sample")
            vals.append(v)
        rows.append(vals)
    return TextTable(np.array(rows, dtype=float), header, src)
