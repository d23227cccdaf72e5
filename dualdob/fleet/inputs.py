"""The input folder of ``dualdob fleet run``: which files are units, and what is refused.

Every ``*.h5`` / ``*.hdf5`` file under the folder (recursively, hidden entries skipped) is a
unit, named by its file stem. :func:`discover_units` refuses, with one line and before
anything is written: a missing or empty folder, a folder without such files, a folder whose
HDF5 files are of several schemas (a dualdob sweep beside an HDF5 file of another schema, or
sweeps of two versions of the schema),
two files of one unit name (names compare case-insensitively: they are output folder names),
a unit name that cannot be a folder name, and an output folder inside the input folder. A
file that *claims* to be a unit but cannot be read (truncated, corrupt) is not refused here:
that unit fails with its reason and the others go on.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import h5py

from dualdob import __version__
from dualdob.errors import DualdobInputError
from dualdob.sniff import sniff

__all__ = ["UnitInput", "discover_units", "check_output_folder", "unit_hash", "SWEEP_SUFFIXES"]

SWEEP_SUFFIXES = (".h5", ".hdf5")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")


@dataclass(frozen=True)
class UnitInput:
    """One unit of the input folder.

    Attributes
    ----------
    name : str
        File stem; also the name of the unit's output folder.
    path : Path
    kind : str
        What :func:`dualdob.sniff.sniff` says (``sweep``, or ``hdf5`` for an unreadable one).
    """

    name: str
    path: Path
    kind: str


def _inside(child: Path, parent: Path) -> bool:
    try:
        child.relative_to(parent)
        return True
    except ValueError:
        return False


def discover_units(input_dir: str | os.PathLike[str], output_dir: str | os.PathLike[str] | None = None
                   ) -> list[UnitInput]:
    """The units of ``input_dir``, sorted by name (module docstring for what is refused).

    Raises
    ------
    DualdobInputError
    """

    src = Path(input_dir)
    if not src.exists():
        raise DualdobInputError(f"{src}: no such folder; pass the folder of the lot's sweep files")
    if not src.is_dir():
        raise DualdobInputError(f"{src} is a file, not a folder; pass the folder that holds the lot's sweep files "
                                "(one <unit>.h5 per unit)")
    root = src.resolve()
    if output_dir is not None:
        out = Path(output_dir).resolve()
        if _inside(out, root):
            raise DualdobInputError(f"-o {output_dir}: the output folder lies inside the input folder {src}; "
                                    "choose a folder beside it (e.g. -o fleet next to sweeps/)")
    files = []
    any_file = False
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for fn in sorted(filenames):
            if fn.startswith("."):
                continue
            any_file = True
            if fn.lower().endswith(SWEEP_SUFFIXES):
                files.append(Path(dirpath) / fn)
    if not any_file:
        raise DualdobInputError(f"{src}: the folder is empty; put the lot's sweep files there "
                                f"(`dualdob simulate fleet -o {src}` writes a synthetic lot)")
    if not files:
        raise DualdobInputError(f"{src}: no sweep files (*.h5, *.hdf5) in the folder; each unit needs one "
                                "dualdob sweep file (`dualdob simulate sweep` writes the format)")
    units: list[UnitInput] = []
    foreign: list[tuple[Path, str]] = []
    for f in files:
        k = sniff(f)
        if k.kind == "hdf5" and k.detail.startswith("schema"):
            foreign.append((f, k.detail))
        units.append(UnitInput(f.stem, f, k.kind))
    versions: dict[str, Path] = {}
    for u in units:
        if u.kind == "sweep":
            versions.setdefault(_sweep_version(u.path), u.path)
    if len(versions) > 1:
        (va, fa), (vb, fb) = list(versions.items())[:2]
        raise DualdobInputError(f"{src}: mixed schemas: {fa.relative_to(root)} is dualdob.sweep version {va} but "
                                f"{fb.relative_to(root)} is version {vb}; convert the lot to one version")
    if foreign:
        n_sweep = sum(u.kind == "sweep" for u in units)
        f, detail = foreign[0]
        raise DualdobInputError(f"{src}: mixed schemas: {f.relative_to(root)} is an HDF5 file of {detail} beside "
                                f"{n_sweep} dualdob.sweep file(s); move it out of the folder")
    seen: dict[str, Path] = {}
    for u in units:
        if not _NAME.match(u.name):
            raise DualdobInputError(f"{u.path}: the unit name {u.name!r} cannot be a folder name; rename the file "
                                    "(letters, digits, . _ + -)")
        key = u.name.lower()
        if key in seen:
            raise DualdobInputError(f"{src}: duplicate unit name {u.name!r}: {seen[key].relative_to(root)} and "
                                    f"{u.path.relative_to(root)}; rename one of them")
        seen[key] = u.path
    return sorted(units, key=lambda u: u.name)


def _sweep_version(path: Path) -> str:
    try:
        with h5py.File(path, "r") as f:
            v = f.attrs.get("version")
    except (OSError, ValueError):
        return "unreadable"
    return str(v.item() if hasattr(v, "item") else v)


def check_output_folder(path: str | os.PathLike[str]) -> Path:
    """Create ``path`` (and parents) if needed and prove it writable with a temporary file.

    Raises
    ------
    DualdobInputError
        The path is a file, lies under a file, or cannot be written.
    """

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise DualdobInputError(f"-o {path}: is a file, not a folder; choose a folder for the fleet's results")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".dualdob-write-test.", dir=out)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise DualdobInputError(f"-o {path}: cannot write there ({exc.strerror or exc}); choose a writable folder") from None
    return out


def unit_hash(sweep_bytes: bytes, platform_bytes: bytes, options: Mapping[str, Any]) -> str:
    """SHA-256 of what a unit's results depend on: its sweep file, the platform file, the
    options and the dualdob version."""

    h = hashlib.sha256()
    for part in (sweep_bytes, platform_bytes, json.dumps(dict(options), sort_keys=True).encode(), __version__.encode()):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()
