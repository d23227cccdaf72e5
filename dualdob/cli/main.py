"""The ``dualdob`` command: a click group whose subcommands live in ``cli/cmd_*.py``.

Each ``cmd_<name>.py`` module defines ``command`` (a click command or group); it is imported
only when used, and ``dualdob --help`` lists the commands from the table of
:mod:`dualdob.cli.commands`, so it imports none of them. Errors: a :class:`DualdobInputError`
becomes one line on stderr and exit status 2; click's usage errors exit 2 too; anything
else is an internal error, exit status 1 (traceback with ``-v``).
"""

from __future__ import annotations

import gc
import logging
import sys
import warnings
from typing import Any

import click

from dualdob import __version__
from dualdob.atomic import STORAGE_ERRNOS, storage_error_message
from dualdob.cli.commands import COMMANDS, load_command
from dualdob.cli.optionnames import in_flags, named_errors
from dualdob.errors import DualdobInputError, DualdobWarning

__all__ = ["main", "cli"]

class _StderrHandler(logging.StreamHandler):
    """Writes to the ``sys.stderr`` of the moment (not the one at set-up: tests redirect it)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


class _Formatter(logging.Formatter):
    """``dualdob: [  1.23 s] tune: search ...`` for progress and debug lines (the time since the
    process started), ``dualdob: warning: name: ...`` for warnings."""

    def format(self, record: logging.LogRecord) -> str:
        name = record.name[len("dualdob."):] if record.name.startswith("dualdob.") else record.name
        msg = record.getMessage()
        if record.exc_info:
            msg += "\n" + self.formatException(record.exc_info)
        if record.levelno >= logging.WARNING:
            return f"dualdob: {record.levelname.lower()}: {name}: {msg}"
        return f"dualdob: [{record.relativeCreated / 1e3:7.2f} s] {name}: {msg}"


def _setup_logging() -> None:
    """One handler on the root logger (warnings of any library); the ``dualdob`` tree alone is
    raised by ``-v`` (INFO: stages and timings) and ``-vv`` (DEBUG), so third-party debug
    output (h5py, matplotlib's font manager) never floods stderr."""
    root = logging.getLogger()
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        h = _StderrHandler(sys.stderr)
        h.setFormatter(_Formatter())
        root.addHandler(h)
    if root.level == logging.NOTSET or root.level < logging.WARNING:
        root.setLevel(logging.WARNING)
    logging.getLogger("dualdob").setLevel(logging.NOTSET)


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """Warnings as one line on stderr, the way the commands print their own: ``dualdob:
    warning: <message>`` (a library's warnings name their category). Python's default form
    (the raising module's path and source line) says nothing to the user of a command. A warning
    that names options names them by the running command's flags."""
    kind = "" if issubclass(category, DualdobWarning) else f"{category.__name__}: "
    click.echo(f"dualdob: warning: {kind}{in_flags(message)}", err=True)


def _set_verbosity(ctx: click.Context, param: click.Parameter, value: int) -> None:
    if value:
        logging.getLogger("dualdob").setLevel(logging.INFO if value == 1 else logging.DEBUG)


def _add_common_options(cmd: click.Command, path: tuple[str, ...]) -> click.Command:
    """Give every (sub)command ``--version`` and ``-v/--verbose`` as the group has them, and its
    input errors worded with its flags (:mod:`dualdob.cli.optionnames`); ``path``: its words after ``dualdob``."""
    if getattr(cmd, "_dualdob_common", False):
        return cmd
    named_errors(cmd, path)
    names = {o for p in cmd.params for o in getattr(p, "opts", [])}
    if "--version" not in names:
        click.version_option(__version__, "--version", prog_name="dualdob")(cmd)
    if "--verbose" not in names:
        cmd.params.append(click.Option(["-v", "--verbose"], count=True, expose_value=False, callback=_set_verbosity,
                                       help="Log progress to stderr (-vv for debug)."))
    if isinstance(cmd, click.Group):
        for word, sub in cmd.commands.items():
            _add_common_options(sub, (*path, word))
    cmd._dualdob_common = True  # type: ignore[attr-defined]
    return cmd


class _LazyGroup(click.Group):
    """Subcommands from :data:`dualdob.cli.commands.COMMANDS`: a command's module is imported when
    the command is looked up, and the group's own help lists the table's short help instead."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        cmd = load_command(name)
        return None if cmd is None else _add_common_options(cmd, (name,))

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # click's own would look up (import) every command for its short help: a group of bare
        # commands holding the table's texts is drawn by click itself instead
        stand_ins = click.Group(self.name, commands={w: click.Command(w, help=e.short_help) for w, e in COMMANDS.items()})
        stand_ins.format_commands(ctx, formatter)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="dualdob")
@click.option("-v", "--verbose", count=True, help="Log progress to stderr (-vv for debug).")
@click.pass_context
def cli(ctx: click.Context, verbose: int) -> None:
    """dualdob: swept-sine data -> models -> dual-DOB compensators -> firmware.

    \b
    Example:
      dualdob analyze --design paper --freqs 1,2,3,10
    """
    if verbose:
        logging.getLogger("dualdob").setLevel(logging.INFO if verbose == 1 else logging.DEBUG)
    ctx.ensure_object(dict)["verbose"] = verbose


def _internal_error(exc: BaseException, verbose: bool) -> None:
    """Exit 1 with one line (a library's message may span lines), or re-raise with ``-v``."""
    if verbose:
        raise exc
    msg = " ".join(str(exc).split())
    click.echo(f"dualdob: internal error: {type(exc).__name__}: {msg} (rerun with -v for a traceback)", err=True)
    sys.exit(1)


def main(argv: list[str] | None = None) -> Any:
    """Console entry point."""
    verbose = any(a in ("-v", "-vv", "--verbose") for a in (argv if argv is not None else sys.argv[1:]))
    _setup_logging()
    shown, warnings.showwarning = warnings.showwarning, _show_warning
    try:
        return cli.main(args=argv, prog_name="dualdob", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.Abort:
        click.echo("dualdob: aborted", err=True)
        sys.exit(1)
    except click.UsageError as exc:
        hint = f" (see 'dualdob {exc.ctx.command_path.split(' ', 1)[1]} --help')" if exc.ctx and " " in exc.ctx.command_path else ""
        click.echo(f"dualdob: error: {exc.format_message()}{hint}", err=True)
        sys.exit(2)
    except click.ClickException as exc:
        click.echo(f"dualdob: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code if exc.exit_code else 1)
    except DualdobInputError as exc:
        click.echo(f"dualdob: error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("dualdob: interrupted", err=True)
        sys.exit(130)
    except OSError as exc:
        if exc.errno not in STORAGE_ERRNOS or verbose:
            _internal_error(exc, verbose)
        # a write outside the atomic writer (a library's own file): the same one line
        click.echo(f"dualdob: error: {storage_error_message(exc.filename or 'the output', exc)}", err=True)
        sys.exit(2)
    except Exception as exc:  # internal error
        _internal_error(exc, verbose)
    finally:
        warnings.showwarning = shown
        if argv is None:
            # the process's own command line: the process ends when this returns. Frozen, the
            # objects of the imports (scipy, cvxpy: tens of thousands) are left out of the
            # collector's passes at interpreter shutdown, a large part of a short command's wall
            # time; they are still released by reference count. In-process callers pass argv.
            gc.freeze()
