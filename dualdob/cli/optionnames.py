"""The command line's spelling of the fields the domain names in its errors, warnings and texts.

The domain and app layers name an option by its field (the API keyword or dataclass field:
``duration_s``), written ``{duration_s}`` in a message template
(:meth:`dualdob.errors.DualdobInputError.on`, :meth:`dualdob.errors.DualdobWarning.on`, and
:class:`dualdob.errors.Worded` for a text returned as data); ``str()`` shows the field itself, what an
API caller passed. Each command rewords the errors raised under it with its own flags
(:func:`named_errors`, installed on every command by :mod:`dualdob.cli.main`): a field is the flag

1. of :data:`RENAMED` for that command (a field whose parameter is called otherwise),
2. of the command's click parameter of the same name (``amplitude`` -> ``--amplitude``),
3. spelled like the field (``firmware_format`` -> ``--firmware-format``, ``Ca`` -> ``--ca``).

A field of another command is written with that command's path, dotted: ``{identify.ga_form}``
(``--ga-form`` of ``dualdob identify``); an API caller reads the last part, ``ga_form``.

Warnings and texts are rendered where they leave the program, with the flags of the command
running then (:func:`running_names`, set by :func:`named_errors` for the command's call). A text
that other commands show too (model.json's, read by ``report``, shown by ``demo``) names its own
command's fields dotted, ``{identify.sampling}``, so it reads the same under each.

* printed: a warning through :mod:`dualdob.cli.main`'s ``showwarning``, a command's own lines
  and its ``--json`` output through :func:`in_flags`;
* written: a file the command writes reads as the command prints, so a control engineer reading
  ``model.json``'s diagnostics (or the report, export's JSON, a fleet unit's files) finds the flags
  to rerun with: the command renders the texts with its flags before writing
  (``write_model(..., name=...)``, ``build_report(..., name=...)``). The same file written through
  the API holds the API's reading (the fields); no file holds a template, so no reader meets a
  brace. ``design.json`` is written by the API for both (:func:`dualdob.app.api.tune`), and names
  its options by field, as its ``inputs.options`` record does.

A text that must show a flag whoever reads it (a command line to copy, a generated header's
comment) is listed, with its reason, in ``tests/test_option_names.py``.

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
from contextvars import ContextVar
from typing import Any

import click

from dualdob.cli.commands import command_at
from dualdob.errors import DualdobInputError, reworded

__all__ = ["RENAMED", "option_namer", "named_errors", "running_names", "in_flags", "fleet_stage_names",
           "FLEET_STAGE_COMMAND"]

#: Per command path (the words after ``dualdob``), the fields whose flag is not found by the
#: parameter's name or the field's spelling.
RENAMED: dict[tuple[str, ...], dict[str, str]] = {
    ("tune",): {"fleet_dir": "--fleet", "robust": "--robust-*"},
    ("verify",): {"duration_s": "--duration", "freqs_hz": "--freqs"},
    ("analyze",): {"freqs_hz": "--freqs"},
    ("export",): {"formats": "--format", "on_inexact": "--allow-inexact"},
    ("identify",): {"band_ga_hz": "--band-ga", "band_gp_hz": "--band-gp", "fix_ta_s": "--fix-ta", "validation": "--validate",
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


def _no_flags(field: str) -> str | None:
    """Outside a command: every option by its field."""
    return None


#: The ``field -> flag`` naming of the command running now (:func:`named_errors` sets it for its call).
_RUNNING: ContextVar[Callable[[str], str | None]] = ContextVar("dualdob_running_command", default=_no_flags)


def running_names() -> Callable[[str], str | None]:
    """``field -> flag`` of the command running now (the fields themselves outside a command)."""
    return _RUNNING.get()


def in_flags(data: Any) -> Any:
    """``data`` with its worded texts, errors and warnings in the running command's flags.

    :func:`dualdob.errors.reworded` with :func:`running_names`: a text, or the dicts, lists and
    tuples of a JSON document or a list of warnings (plain strings and other values as they are).
    """
    return reworded(data, running_names())


def named_errors(command: click.Command, path: Sequence[str]) -> click.Command:
    """``command`` with the :class:`DualdobInputError` raised under it worded with its flags, and
    its flags the :func:`running_names` while it runs (its warnings and texts are printed with them)."""
    callback = command.callback
    if callback is None or getattr(callback, "_dualdob_named", False):
        return command
    name = option_namer(path, command)

    @functools.wraps(callback)
    def run(*args: Any, **kwargs: Any) -> Any:
        running = _RUNNING.set(name)
        try:
            return callback(*args, **kwargs)
        except DualdobInputError as exc:
            exc.name_options(name)
            raise
        finally:
            _RUNNING.reset(running)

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
