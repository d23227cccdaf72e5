"""Reading the versioned JSON documents of dualdob (``model.json``, ``design.json``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["read_versioned_json"]


def read_versioned_json(path: str | Path, *, schema: str, version: int, error: type[Exception], what: str,
                        missing_hint: str) -> dict[str, Any]:
    """Parse ``path`` and check its ``schema`` and ``version``.

    Parameters
    ----------
    path : path-like
    schema, version : the expected root ``schema`` name and ``version``
    error : exception class raised with a one-line message naming the file
    what : e.g. ``"design file"``
    missing_hint : what to do when the file does not exist

    Returns
    -------
    dict
        The top-level object.
    """
    src = str(path)
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{src}: {what} not found; {missing_hint}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{src}: cannot read {what} ({exc})") from None
    except json.JSONDecodeError as exc:
        raise error(f"{src}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    if not isinstance(doc, dict):
        raise error(f"{src}: expected a JSON object at the top level")
    if doc.get("schema") != schema:
        raise error(f"{src}: schema is {doc.get('schema')!r}, expected '{schema}'")
    if doc.get("version") != version:
        raise error(f"{src}: {schema} version {doc.get('version')!r} is not supported (this dualdob reads version {version})")
    return doc
