"""The table of subcommands (``dualdob.cli.commands``) against the command modules themselves.

``dualdob --help`` lists the commands from the table so that it imports none of their modules;
these tests hold the table to the modules (the same words, each line the command's own short
help, the listing as click itself would draw it from the loaded commands) and check in a fresh
process that the top-level help loads neither a command module nor scipy.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import click

import dualdob.cli
from dualdob.cli.commands import COMMANDS, command_at, load_command
from dualdob.cli.main import cli


def _modules_on_disk() -> dict[str, str]:
    return {i.name[4:].replace("_", "-"): f"dualdob.cli.{i.name}"
            for i in pkgutil.iter_modules(dualdob.cli.__path__) if i.name.startswith("cmd_")}


def test_table_names_every_command_module_and_no_other():
    assert {w: e.module for w, e in COMMANDS.items()} == _modules_on_disk()
    assert list(COMMANDS) == sorted(COMMANDS)   # the order dualdob --help lists


def test_each_line_is_the_command_s_own_short_help():
    for word, entry in COMMANDS.items():
        cmd = load_command(word)
        assert isinstance(cmd, click.Command)
        assert entry.short_help == cmd.get_short_help_str(limit=10**6), word


def test_listing_is_what_click_draws_from_the_loaded_commands():
    """Oracle: a plain click group holding the loaded commands formats its own Commands section."""
    plain = click.Group("dualdob", commands={w: load_command(w) for w in COMMANDS})
    for width in (60, 80, 120):
        ours, theirs = click.HelpFormatter(width=width), click.HelpFormatter(width=width)
        cli.format_commands(click.Context(cli), ours)
        plain.format_commands(click.Context(plain), theirs)
        assert ours.getvalue() == theirs.getvalue(), width


def test_top_level_help_loads_no_command_module_and_no_scipy():
    code = ("import sys, json\nfrom dualdob.cli.main import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith(('dualdob', 'scipy')))), file=sys.stderr)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = json.loads(out.stderr.strip().splitlines()[-1])
    assert not [m for m in loaded if m.startswith("dualdob.cli.cmd_") or m.startswith("scipy")], loaded
    for word in COMMANDS:
        assert f"  {word} " in out.stdout


def test_command_at_walks_groups_and_refuses_unknown_words():
    assert command_at(("simulate", "sweep")).name == "sweep"
    assert command_at(("simulate", "nonesuch")) is None
    assert command_at(("tune", "anything")) is None      # tune is not a group
    assert command_at(()) is None
    assert cli.get_command(click.Context(cli), "nonesuch") is None


def test_excite_loads_neither_scipy_signal_nor_the_identification_stack():
    """``dualdob excite`` holds its wall-time target (bench/results/bench_excite.txt, <= 1 s for 2^16
    samples) only without scipy.signal (0.4-0.55 s with the scipy.stats it imports) and the planner."""
    code = ("import sys, json\nimport dualdob.cli.cmd_excite\n"
            "print(json.dumps(sorted(m for m in ('scipy.signal', 'scipy.stats', 'dualdob.sysid', 'dualdob.app.plan') "
            "if m in sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []
