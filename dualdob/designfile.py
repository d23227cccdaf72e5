"""Reading designs: a platform's named design or a ``design.json`` file.

``design.json`` has schema ``dualdob.design``, version 1 (full layout in the README and
written by ``dualdob tune``). The part every command needs is::

    {"schema": "dualdob.design", "version": 1,
     "Cfa": {"num": [...], "den": [...], ...},
     "Cfp": {"num": [...], "den": [...], ...},
     "models": {"Ga": {"num": ..., "den": ...}, "Gp": {...}, "delay_s": 0.025,
                "Ga_delay_s": 0.0003}}                                           # optional

``models`` holds the observer models the compensators were designed on; without it the
platform's models are used. ``Ga_delay_s`` (optional) is the dead time of the plant the design
was tuned on (an identified ``Ga~ e^{-s tau}``): a plant property, recorded for the reader and
the firmware header, not used by the observers.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

from .atomic import write_json_atomic
from .designdoc import DesignRecord
from .errors import DesignFileError
from .jsondoc import read_versioned_json
from .lti import Rational, parse_rational
from .platform import Design, Platform

__all__ = ["DESIGN_SCHEMA", "DESIGN_VERSION", "load_design", "read_design_record", "resolve_design", "write_design"]

DESIGN_SCHEMA = "dualdob.design"
DESIGN_VERSION = 1


def _tf(obj: Mapping[str, Any], key: str, src: str) -> Rational:
    if key not in obj:
        raise DesignFileError(f"{src}: missing key '{key}' (an object with 'num' and 'den')")
    try:
        g = parse_rational(obj[key], where=f"{src}: {key}")
    except ValueError as exc:
        raise DesignFileError(str(exc)) from None
    bad = [p for p in g.poles() if p.real >= 0 and abs(p) > 1e-12]
    if bad:
        raise DesignFileError(f"{src}: {key} is unstable (pole at {bad[0]:.4g} rad/s); a compensator must be stable")
    return g


def _read(path: str | Path) -> Any:
    return read_versioned_json(path, schema=DESIGN_SCHEMA, version=DESIGN_VERSION, error=DesignFileError,
                               what="design file", missing_hint="run 'dualdob tune' to write one, or name a design of the platform file "
                               "(e.g. paper)")


def read_design_record(path: str | Path) -> DesignRecord:
    """Read a ``design.json`` file into its typed record (every section; :func:`load_design`
    reads the compensators and models a command runs).

    Raises
    ------
    DesignFileError
        Missing file, invalid JSON, wrong schema or version, a section of the wrong kind.
    """
    return DesignRecord.from_json(_read(path), str(path))


def load_design(path: str | Path) -> Design:
    """Read a ``design.json`` file.

    Raises
    ------
    DesignFileError
        Missing file, invalid JSON, wrong schema or version, missing or malformed key.
    """
    src = str(path)
    doc = _read(path)
    cfa = _tf(doc, "Cfa", src)
    cfp = _tf(doc, "Cfp", src)
    gam = gpm = None
    mdelay = gadelay = None
    models = doc.get("models")
    if models is not None:
        if not isinstance(models, dict):
            raise DesignFileError(f"{src}: 'models' must be an object")
        if "Ga" in models:
            gam = _tf(models, "Ga", f"{src}: models")
        if "Gp" in models:
            try:
                gpm = parse_rational(models["Gp"], where=f"{src}: models.Gp")
            except ValueError as exc:
                raise DesignFileError(str(exc)) from None
        delays = {}
        for key in ("delay_s", "Ga_delay_s"):
            if key in models:
                d = models[key]
                if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d < 0:
                    raise DesignFileError(f"{src}: models.{key} must be a non-negative number of seconds, got {d!r}")
                delays[key] = float(d)
        mdelay = delays.get("delay_s")
        gadelay = delays.get("Ga_delay_s")
    return Design(name=str(doc.get("name", Path(path).stem)), Cfa=cfa, Cfp=cfp,
                  Ga_model=gam, Gp_model=gpm, model_delay_s=mdelay, Ga_delay_s=gadelay)


def resolve_design(spec: str, platform: Platform) -> Design:
    """A design from ``spec``: a name of the platform's designs (``"paper"``) or a JSON path.

    Raises
    ------
    DesignFileError, PlatformFileError
    """
    if spec in platform.designs:
        return platform.design(spec)
    if spec.endswith(".json") or Path(spec).exists():
        return load_design(spec)
    return platform.design(spec)  # raises with the list of known names


def write_design(path: str | Path, doc: DesignRecord | Mapping[str, Any]) -> None:
    """Write a ``design.json`` record (or its JSON object) atomically, after checking it reads back
    with :func:`load_design`.

    ``doc`` must hold ``schema``, ``version``, ``Cfa``, ``Cfp`` and ``models``
    (``Ga``, ``Gp``, ``delay_s``); extra keys are kept.

    Raises
    ------
    DesignFileError
        If ``doc`` lacks a required part.
    """
    if isinstance(doc, DesignRecord):
        doc = doc.to_json()
    if doc.get("schema") != DESIGN_SCHEMA or doc.get("version") != DESIGN_VERSION:
        raise DesignFileError(f"{path}: refusing to write a design without schema {DESIGN_SCHEMA} v{DESIGN_VERSION}")
    models = doc.get("models")
    if not isinstance(models, Mapping) or not all(k in models for k in ("Ga", "Gp", "delay_s")):
        raise DesignFileError(f"{path}: a design must carry models.Ga, models.Gp and models.delay_s")
    for k in ("Cfa", "Cfp"):
        _tf(doc, k, str(path))
    write_json_atomic(path, doc)
