"""Say what a file is before reading it, so a wrong file gets a message that leads.

A user who passes ``model.json`` to ``identify`` or ``sweep.h5`` to ``tune --model`` should be told
what the file is and which command takes it, not a parser's complaint about a missing sample rate
or an undecodable byte. :func:`sniff` reads at most the first 64 kB (and, for HDF5, the root
attributes) and never fails on a readable file; :func:`expect` turns a mismatch into one
:class:`~dualdob.errors.DualdobInputError` line.

Kinds
-----
``sweep`` (HDF5, schema ``dualdob.sweep``), ``hdf5`` (HDF5 of another schema), ``mat5``,
``mat73`` (MATLAB v5 / v7.3 MAT-files), ``uff`` (Universal File Format, ASCII or binary),
``model``, ``design``, ``firmware``, ``verify`` (dualdob JSON documents), ``json`` (other JSON),
``platform`` (TOML), ``image`` (PNG, JPEG, PDF, SVG), ``html``, ``table`` (a text table),
``empty`` (no bytes, or no data rows), ``unknown`` (a binary ``.mat`` / ``.h5`` name without its
format's header), ``directory``, ``missing``.

Examples
--------
>>> import tempfile, pathlib
>>> p = pathlib.Path(tempfile.mkdtemp()) / "design.json"
>>> _ = p.write_text('{"schema": "dualdob.design", "version": 1}')
>>> sniff(p).kind
'design'
>>> expect(p, {"sweep", "table", "uff", "mat5", "mat73"}, "identify")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
dualdob.errors.DualdobInputError: ...design.json is a dualdob design (design.json), not an input of identify; ...
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import h5py

from .errors import DualdobInputError

__all__ = ["FileKind", "sniff", "expect"]

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_HEAD_BYTES = 65536

# What each kind is called in a message, and which command takes it; the hint is a message template
# (DualdobInputError.on): options as {command.field}, so every command words them as their own does.
_DESCRIPTION = {
    "sweep": ("a dualdob sweep file (HDF5)", "`dualdob identify` takes it"),
    "hdf5": ("an HDF5 file of another schema", "dualdob reads HDF5 of schema dualdob.sweep "
             "(`dualdob simulate sweep` writes one); export the data as CSV, UFF 58 or .mat"),
    "mat5": ("a MATLAB v5 MAT-file", "`dualdob identify` takes it (name the variables with options)"),
    "mat73": ("a MATLAB v7.3 MAT-file", "`dualdob identify` takes it (name the variables with options)"),
    "uff": ("a Universal File Format file", "`dualdob identify` takes it (`dualdob identify {identify.list} FILE` shows its records)"),
    "model": ("a dualdob model (model.json)", "`dualdob tune {tune.model}` and `dualdob report` take it"),
    "design": ("a dualdob design (design.json)", "`dualdob verify`, `dualdob export` or `dualdob analyze {analyze.design}` take it"),
    "firmware": ("a dualdob firmware export", "it is an output of `dualdob export`"),
    "verify": ("a dualdob verification result", "`dualdob report` takes it"),
    "json": ("a JSON document of no dualdob schema", "dualdob's JSON inputs are model.json and design.json"),
    "platform": ("a platform file (TOML)", "pass it with {verify.platform}"),
    "image": ("an image", "it is an output ({verify.plot_path}); pass the data file instead"),
    "html": ("an HTML page", "it is an output of `dualdob report`; pass the data file instead"),
    "table": ("a text table", "`dualdob identify` takes it (with {identify.fs_hz} for time series or {identify.is_frf})"),
    "empty": ("empty", "it holds no data rows; check the step that wrote it"),
    "unknown": ("not a file dualdob reads", "dualdob reads sweep.h5, CSV/ASCII tables, UFF 58 and MATLAB .mat files"),
    "directory": ("a folder", "pass a file inside it"),
    "missing": ("missing", "check the path"),
}
_JSON_SCHEMAS = {"dualdob.model": "model", "dualdob.design": "design", "dualdob.firmware": "firmware",
                 "dualdob.verify": "verify"}


@dataclass(frozen=True)
class FileKind:
    """What a file is.

    Attributes
    ----------
    kind : str
        One of the kinds of the module docstring.
    description : str
        E.g. ``"a dualdob design (design.json)"``.
    hint : str
        Which command takes such a file, or what to do instead: a template naming options as
        ``{command.field}`` (:meth:`dualdob.errors.DualdobInputError.on`).
    detail : str
        Extra facts read from the file (e.g. the schema of a foreign HDF5 file), or ``""``.
    """

    kind: str
    description: str
    hint: str
    detail: str = ""


def _kind(kind: str, detail: str = "") -> FileKind:
    description, hint = _DESCRIPTION[kind]
    return FileKind(kind, description, hint, detail)


def _hdf5_kind(path: Path, head: bytes) -> FileKind:
    if head[:128].lstrip().startswith(b"MATLAB 7.3 MAT-file"):
        return _kind("mat73")
    try:
        with h5py.File(path, "r") as f:
            schema = f.attrs.get("schema")
    except (OSError, ValueError):
        return _kind("hdf5", "unreadable HDF5 (truncated?)")
    if isinstance(schema, bytes):
        schema = schema.decode("utf-8", "replace")
    if schema == "dualdob.sweep":
        return _kind("sweep")
    return _kind("hdf5", f"schema {schema!r}" if schema is not None else "no schema attribute")


def _is_uff(text: str) -> bool:
    lines = [ln.strip() for ln in text.splitlines()[:4] if ln.strip()]
    return len(lines) >= 2 and lines[0] == "-1" and lines[1].split()[0].rstrip("b").isdigit()


def _text_kind(path: Path, head: bytes) -> FileKind:
    text = head.decode("utf-8", "replace")
    stripped = text.lstrip("\ufeff \t\r\n")
    if not stripped:
        return _kind("empty")
    if stripped.startswith("{"):
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError, OSError):
            return _kind("json", "not valid JSON")
        schema = doc.get("schema") if isinstance(doc, dict) else None
        kind = _JSON_SCHEMAS.get(schema, "json")
        return _kind(kind, f"schema {schema!r}" if kind == "json" and schema is not None else "")
    low = stripped[:512].lower()
    if low.startswith("<svg") or (low.startswith("<?xml") and "<svg" in low):
        return _kind("image")
    if low.startswith("<!doctype html") or low.startswith("<html"):
        return _kind("html")
    if _is_uff(stripped):
        return _kind("uff")
    if path.suffix.lower() == ".toml":
        return _kind("platform")
    rows = [ln for ln in stripped.splitlines() if ln.strip() and not ln.lstrip().startswith(("#", "%", ";"))]
    if not any(any(ch.isdigit() for ch in ln) for ln in rows):
        return _kind("empty", "no data rows")
    return _kind("table")


def sniff(path: str | os.PathLike[str]) -> FileKind:
    """Tell what ``path`` is from its first bytes (and HDF5 root attributes).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    FileKind
        Never raises for a path that exists and is readable; ``missing`` / ``directory`` otherwise.

    Examples
    --------
    >>> sniff("/no/such/file").kind
    'missing'
    """
    p = Path(path)
    if p.is_dir():
        return _kind("directory")
    try:
        with open(p, "rb") as fh:
            head = fh.read(_HEAD_BYTES)
    except FileNotFoundError:
        return _kind("missing")
    except OSError as exc:
        return _kind("missing", exc.strerror or str(exc))
    if not head:
        return _kind("empty", "0 bytes")
    if head.startswith(_HDF5_MAGIC) or (len(head) > 520 and head[512:520] == _HDF5_MAGIC):
        return _hdf5_kind(p, head)
    if head.startswith(b"MATLAB 5.0 MAT-file") or head[:116].startswith(b"MATLAB"):
        return _kind("mat5")
    if head.startswith((b"\x89PNG", b"\xff\xd8\xff", b"%PDF", b"GIF8")):
        return _kind("image")
    suffix = p.suffix.lower()
    if suffix == ".mat":
        return _kind("unknown", "a .mat name but no MATLAB header: not a MAT-file")
    if suffix in (".h5", ".hdf5", ".hdf"):
        return _kind("unknown", f"a {suffix} name but no HDF5 signature: not an HDF5 file")
    return _text_kind(p, head)


def expect(path: str | os.PathLike[str], kinds: Collection[str], command: str) -> FileKind:
    """Check that ``path`` is one of ``kinds``; otherwise raise one line naming what it is.

    Parameters
    ----------
    path : str or path-like
    kinds : collection of str
        The kinds ``command`` accepts.
    command : str
        The command or option, e.g. ``"identify"`` or ``"tune --model"`` (used in the message, a
        template: an option of the domain is written ``{field}``, e.g. ``"identify {mimo}"``).

    Returns
    -------
    FileKind
        What the file is (one of ``kinds``).

    Raises
    ------
    DualdobInputError
        ``"<path> is <what>, not an input of <command>; <hint>"``.
    """
    k = sniff(path)
    if k.kind in kinds:
        return k
    if k.kind == "missing":
        raise DualdobInputError(f"{path}: no such file{'; ' + k.detail if k.detail else ''}; check the path")
    extra = f" ({k.detail})" if k.detail else ""
    raise DualdobInputError.on(None, f"{path} is {k.description}{extra}, not an input of {command}; {k.hint}")
