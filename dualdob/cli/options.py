"""Option parsing shared by the commands."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import click
import numpy as np

from dualdob.designfile import load_design, resolve_design
from dualdob.platform import reference_platform_path
from dualdob.sniff import expect

from .optionnames import in_flags

__all__ = ["platform_option", "json_option", "echo_json", "design_from_cli", "shown_path"]


platform_option = click.option(
    "--platform", "platform_path", type=click.Path(dir_okay=False), default=None,
    help="Platform TOML file (default: the bundled reference platform).",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")


def shown_path(path: Any) -> str:
    """A path as a user should read it: the bundled reference platform by its place in the
    package, a file below the working folder relative to it, anything else as given."""

    p = Path(str(path))
    try:
        if p.resolve() == reference_platform_path().resolve():
            return "bundled dualdob/data/reference_platform.toml"
        rel = os.path.relpath(p.resolve(), Path.cwd())
    except (OSError, ValueError):
        return str(path)
    return rel if not rel.startswith("..") else str(path)


def design_from_cli(spec: str, platform: Any, command: str) -> Any:
    """The design a command is given: a name of the platform's designs (``paper``) or a file,
    which must be a design.json (a model, sweep or image is named as what it is, with the
    command that takes it)."""
    if spec in platform.designs:
        return platform.design(spec)
    if Path(spec).exists():
        expect(spec, {"design"}, command)
        return load_design(spec)
    return resolve_design(spec, platform)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as JSON on stdout (non-finite numbers become null; worded texts in the
    running command's flags, :func:`dualdob.cli.optionnames.in_flags`)."""
    def clean(x: Any) -> Any:
        if isinstance(x, float) and not np.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.generic):
            return clean(x.item())
        return x
    click.echo(json.dumps(clean(in_flags(obj)), indent=2))
