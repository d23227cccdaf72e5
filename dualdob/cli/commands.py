"""The table of ``dualdob``'s subcommands: each word's module and the line ``dualdob --help`` lists.

Each ``cmd_<word>.py`` module defines ``command`` (a click command or group) and imports what it
runs on at module level (scipy, cvxpy, h5py: about a second). The group loads a command's module
only when that command runs, or when its own ``--help`` is asked for; ``dualdob --help`` lists the
commands from the short help written here, so it loads none of them. ``tests/test_cli_commands.py``
holds this table to the modules: the same words, and each line the command's own short help.

Examples
--------
>>> COMMANDS["tune"].module
'dualdob.cli.cmd_tune'
>>> sorted(COMMANDS)[:3]
['analyze', 'demo', 'excite']
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass

import click

__all__ = ["CommandEntry", "COMMANDS", "load_command", "command_at"]


@dataclass(frozen=True)
class CommandEntry:
    """One subcommand of ``dualdob``.

    Parameters
    ----------
    module : str
        The module that defines it as ``command``.
    short_help : str
        Its short help (``command.get_short_help_str`` with no length limit), listed by ``dualdob --help``.
    """

    module: str
    short_help: str


def _entry(word: str, short_help: str) -> tuple[str, CommandEntry]:
    return word, CommandEntry(f"dualdob.cli.cmd_{word.replace('-', '_')}", short_help)


#: word -> its module and short help, in the order ``dualdob --help`` lists them (alphabetical).
COMMANDS: dict[str, CommandEntry] = dict([
    _entry("analyze", "Disturbance rejection of NO-DOB, ACC-DOB and Dual-DOB from the exact loop algebra."),
    _entry("demo", "Simulate the sweeps -> identify -> tune -> verify -> export -> report, and summarise."),
    _entry("excite", "Design an excitation: multisine (crest factor minimised), odd or odd-odd random-phase multisine "
                     "(nonlinear-distortion detection), stepped sine or chirp; write it as CSV and MAT (for a rig's "
                     "player), a C header (for firmware) and a sweep-file skeleton that identify reads back with the "
                     "response."),
    _entry("export", "Discretise the design at the loop rates and write firmware coefficients."),
    _entry("fleet", "Calibrate a production lot: every unit's sweep identified, tuned, verified and exported, in "
                    "parallel."),
    _entry("identify", "Estimate FRFs and fit Ga~ and Gp~ in the paper's forms, with 95 % intervals."),
    _entry("platform", "Describe a rig once: write a platform file (init), check one (check)."),
    _entry("report", "Write a self-contained HTML report: a verdict first (stable, constraints met, band figures, "
                     "margins, predicted jitter), then the fits with their warnings, rejection curves, |1 - Ga~ Cfa|, "
                     "time-domain errors, the Table-1 comparison, constraint margins and the exported coefficients."),
    _entry("simulate", "Simulate the platform: identification sweeps with ground truth."),
    _entry("tune", "Tune Cfa (notch) and Cfp (lead-lag) to minimise the band-average of 20log10|E_dual/E_0|."),
    _entry("verify", "Residual line-of-sight error under sinusoidal base motion for NO-DOB, ACC-DOB and Dual-DOB (RMS "
                     "and peak after transients), printed like the paper's Table 1."),
])


def load_command(word: str) -> click.Command | None:
    """The click command ``dualdob WORD`` (its module imported now); None: no such command."""
    entry = COMMANDS.get(word)
    return None if entry is None else importlib.import_module(entry.module).command


def command_at(path: Sequence[str]) -> click.Command | None:
    """The click command ``dualdob PATH`` (``("fleet", "run")``); None: no such command.

    Examples
    --------
    >>> command_at(("fleet", "run")).name
    'run'
    >>> command_at(("nonesuch",)) is None
    True
    """
    if not path:
        return None
    cmd = load_command(path[0])
    for word in path[1:]:
        if not isinstance(cmd, click.Group):
            return None
        cmd = cmd.commands.get(word)
    return cmd
