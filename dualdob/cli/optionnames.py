"""The command line's spelling of the fields the domain names in its errors.

The domain and app layers name an option by its field (the API keyword or dataclass field:
``duration_s``), written ``{duration_s}`` in a message template
(:meth:`dualdob.errors.DualdobInputError.on`); ``str()`` of the error shows the field itself, what an
API caller passed. Each command rewords the errors raised under it with its own flags
(:func:`named_errors`, installed on every command by :mod:`dualdob.cli.main`): a field is the flag

1. of :data:`RENAMED` for that command (a field whose parameter is called otherwise),
2. of the command's click parameter of the same name (``amplitude`` -> ``--amplitude``),
3. spelled like the field (``firmware_format`` -> ``--firmware-format``, ``Ca`` -> ``--ca``).

A field of another command is written with that command's path, dotted: ``{identify.ga_form}``
(``--ga-form`` of ``dualdob identify``); an API caller reads the last part, ``ga_form``.

Examples
--------
>>> from dualdob.errors import SpecificationError
>>> e = SpecificationError.on(None, "{duration_s} must be a positive number of seconds")
>>> str(e)
'duration_s must be a positive number of seconds'
>>> e.render(option_namer(("verify",)))
'--duration must be a positive number of seconds'
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import click

from dualdob.cli.commands import command_at
from dualdob.errors import DualdobInputError

__all__ = ["RENAMED", "option_namer", "named_errors", "fleet_stage_names", "FLEET_STAGE_COMMAND"]

#: Per command path (the words after ``dualdob``), the fields whose flag is not found by the
#: parameter's name or the field's spelling.
RENAMED: dict[tuple[str, ...], dict[str, str]] = {
    ("tune",): {"fleet_dir": "--fleet", "robust": "--robust-*"},
    ("verify",): {"duration_s": "--duration", "freqs_hz": "--freqs"},
    ("analyze",): {"freqs_hz": "--freqs"},
    ("export",): {"formats": "--format"},
    ("identify",): {"band_ga_hz": "--band-ga", "band_gp_hz": "--band-gp", "fix_ta_s": "--fix-ta",
                    "quantity": "--output-quantity", "unit": "--output-unit", "sensitivity": "--output-sensitivity"},
    ("excite",): {"model": "--plan", "targets": "--target", "fs_hz": "--fs", "period_s": "--period", "df_hz": "--df",
                   "band_hz": "--band"},
    ("simulate", "fleet"): {"Ka": "--spread-ka", "wn": "--spread-wn", "xi": "--spread-xi", "Ta": "--spread-ta"},
    ("platform", "init"): {"design": "--design-loops"},
    ("fleet", "run"): {"connect_timeout_s": "--connect-timeout"},
}


def _flag(command: click.Command | None, path: tuple[str, ...], field: str) -> str | None:
    """The flag of ``field`` in ``command`` (at ``path``) by the three rules of the module docstring."""
    if field in RENAMED.get(path, {}):
        return RENAMED[path][field]
    options = [p for p in (command.params if command else ()) if isinstance(p, click.Option)]
    for p in options:
        if p.name == field:
            return max(p.opts, key=len)
    spelled = "--" + field.replace("_", "-").lower()
    return spelled if any(spelled in p.opts for p in options) else None


def option_namer(path: Sequence[str], command: click.Command | None = None) -> Callable[[str], str | None]:
    """``field -> flag`` (None: no flag) for the errors raised under ``dualdob PATH``.

    Parameters
    ----------
    path : sequence of str
        The command's words after ``dualdob`` (``("fleet", "run")``).
    command : click.Command, optional
        That command (default: looked up from ``path``).
    """
    here = tuple(path)

    def name(field: str) -> str | None:
        *other, last = field.split(".")
        if other:
            return _flag(command_at(other), tuple(other), last)
        return _flag(command if command is not None else command_at(here), here, field)

    return name


def named_errors(command: click.Command, path: Sequence[str]) -> click.Command:
    """``command`` with the :class:`DualdobInputError` raised under it worded with its flags."""
    callback = command.callback
    if callback is None or getattr(callback, "_dualdob_named", False):
        return command
    name = option_namer(path, command)

    @functools.wraps(callback)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return callback(*args, **kwargs)
        except DualdobInputError as exc:
            exc.name_options(name)
            raise

    run._dualdob_named = True  # type: ignore[attr-defined]
    command.callback = run
    return command


#: The single-unit command that runs each stage of a fleet unit (``dualdob.fleet.unit``): a
#: unit's reason names that command's options, the ones its stage is rerun with.
FLEET_STAGE_COMMAND: dict[str, tuple[str, ...]] = {
    "read": ("identify",), "identify": ("identify",), "tune": ("tune",), "analyze": ("analyze",),
    "verify": ("verify",), "export": ("export",),
}


def fleet_stage_names(stage: str) -> Callable[[str], str | None]:
    """``field -> flag`` for a fleet unit's ``stage`` (:data:`FLEET_STAGE_COMMAND`; other stages
    as ``fleet run``); module-level so that it travels to the workers by reference."""
    return option_namer(FLEET_STAGE_COMMAND.get(stage, ("fleet", "run")))
