"""Option parsing shared by the commands."""

from __future__ import annotations

import json
from typing import Any

import click
import numpy as np

from dualdob.errors import SpecificationError

__all__ = ["parse_freqs", "platform_option", "json_option", "echo_json"]


def parse_freqs(text: str, *, option: str = "--freqs") -> np.ndarray:
    """Parse ``"1,2,3,10"`` [Hz] into an array; errors name the option.

    Raises
    ------
    SpecificationError
    """
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise SpecificationError(f"{option}: empty list; pass comma-separated frequencies in Hz, e.g. 1,2,3,10")
    try:
        vals = np.array([float(p.lower().removesuffix("hz")) for p in parts])
    except ValueError:
        raise SpecificationError(f"{option}: {text!r} is not a comma-separated list of numbers (Hz)") from None
    if not np.all(np.isfinite(vals)) or np.any(vals <= 0):
        raise SpecificationError(f"{option}: frequencies must be positive and finite (Hz), got {text!r}")
    return vals


platform_option = click.option(
    "--platform", "platform_path", type=click.Path(dir_okay=False), default=None,
    help="Platform TOML file (default: the bundled reference platform).",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")


def echo_json(obj: Any) -> None:
    """Print ``obj`` as JSON on stdout (non-finite numbers become null)."""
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
    click.echo(json.dumps(clean(obj), indent=2))
