"""Every hint names a command and options that exist.

The string literals of every module under ``dualdob/`` (f-strings with their placeholders
blanked) are read with ``ast``, and each ``dualdob CMD [SUB]`` and ``--option`` they name is
checked against the click command tree of ``dualdob.cli.main.cli`` (its commands, subcommands
and their parameters, ``--help`` included):

* ``dualdob CMD`` names a command; for a group, the word after it names one of its subcommands;
* an option in the words right after ``dualdob CMD [SUB]`` (up to a quote, bracket, comma or
  semicolon) is one of that command's;
* any other option of a string that names commands is one of theirs; in ``cli/cmd_X.py`` it may
  also be one of ``X``'s (the command the module defines);
* any other option is one of some command's.

So a hint that a command prints with another command's option (``export`` suggesting
``--design paper``, an option of ``analyze``) fails here, as does an option that no longer exists.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import click
import pytest

from dualdob.cli.main import cli

from .conftest import run_cli_inprocess

ROOT = Path(__file__).resolve().parents[1]
#: An option as hints write it; ``--robust-*`` or ``--spread-{name}`` (a family of options) is read as a prefix.
OPTION = re.compile(r"(?<![\w-])--([a-z][a-z0-9]*(?:-[a-z0-9]+)*)(-\*|-\x00|-$)?")
#: A script's options (``bench/bench_sim.py --stability-only``) are not dualdob's.
SCRIPT = re.compile(r"\S+\.py" + r"((?: [^'\"`(),;&|\n]*)?)")
#: f-string placeholders are blanked to this character.
HOLE = "\x00"
#: Where a command's own words end: a quote, a bracket, a comma, a semicolon, a pipe or ``&&``, a line's
#: end, or the next ``dualdob``.
_RUN = r"((?:(?!dualdob )[^'\"`(),;&|\n])*)"
#: A command as hints write it: ``dualdob CMD [SUB]`` then its words.
COMMAND = re.compile(r"(['\"`]|\brun |\bwith |\bsee )?\bdualdob ([a-z][a-z-]*)((?: [a-z][a-z-]*)?)" + _RUN)


def _tree() -> dict[str, set[str]]:
    """Command path (``"tune"``, ``"simulate sweep"``; a group also under its own name, with the
    union of its subcommands' options) -> its long options."""
    out: dict[str, set[str]] = {}
    ctx = click.Context(cli)

    def opts(c: click.Command) -> set[str]:
        names = {o for p in c.params for o in (*getattr(p, "opts", ()), *getattr(p, "secondary_opts", ()))}
        return {o for o in names if o.startswith("--")} | {"--help"}

    def walk(c: click.Command, path: str) -> set[str]:
        if isinstance(c, click.Group):
            got = set()
            for n in c.list_commands(ctx):
                got |= walk(c.get_command(ctx, n), f"{path} {n}".strip())
            out[path] = got | opts(c)
            return out[path]
        out[path] = opts(c)
        return out[path]

    walk(cli, "")
    return out


TREE = _tree()
GROUPS = {k for k in TREE if k and any(p.startswith(k + " ") for p in TREE)}


def _strings(path: Path) -> list[tuple[int, str]]:
    out = []
    tree = ast.parse(path.read_text(encoding="utf-8"))
    parts = {id(v) for n in ast.walk(tree) if isinstance(n, ast.JoinedStr) for v in n.values}
    for node in ast.walk(tree):
        if id(node) in parts:       # a piece of an f-string: read with the whole string
            continue
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            out.append((node.lineno, node.value))
        elif isinstance(node, ast.JoinedStr):
            out.append((node.lineno, "".join(v.value if isinstance(v, ast.Constant) else HOLE for v in node.values)))
    return out


def _known(opt: str, prefix: bool, commands: list[str]) -> bool:
    pool = set().union(*(TREE[c] for c in commands)) if commands else set()
    return any(o.startswith(opt + "-") for o in pool) if prefix else opt in pool


def problems_of(text: str, command: str | None = None) -> list[str]:
    """What is wrong with the commands and options ``text`` names (empty: nothing).

    ``command``: the command that prints ``text`` when it is known (the module's command for
    ``cli/cmd_X.py``, the command run in a test): every option outside a named command's words
    must then be that command's or a named one's; else it must be some command's.
    """
    bad: list[str] = []
    named: list[str] = []
    in_runs: set[int] = set()
    bare = "|".join(sorted((re.escape(c) for c in TREE if c and " " not in c), key=len, reverse=True))
    mentions = [(m.group(1) is not None, m.group(2), m.group(3).strip(), m.start(4), m.group(4))
                for m in COMMAND.finditer(text)]
    # a command word right before its option ("verify --json", "export with --firmware-format")
    spans = [(m.start(), m.end()) for m in COMMAND.finditer(text)]
    mentions += [(False, m.group(1), "", m.start(2), m.group(2))
                 for m in re.finditer(rf"(?<![\w'`-])({bare}) ((?:with )?--{_RUN[1:-1]})", text)
                 if not any(a <= m.start() < b for a, b in spans)]
    for m in SCRIPT.finditer(text):
        in_runs.update(m.start(1) + o.start() for o in OPTION.finditer(m.group(1)))
    for quoted, cmd, sub, start, run in mentions:
        if cmd not in TREE:
            if quoted:      # prose ("a dualdob sweep file") names no command; a quoted or run one does
                bad.append(f"'dualdob {cmd}' is no command")
            continue
        path = cmd
        if cmd in GROUPS and sub:
            if f"{cmd} {sub}" in TREE:
                path = f"{cmd} {sub}"
            elif quoted:
                bad.append(f"'dualdob {cmd} {sub}' is no subcommand")
                continue
        named.append(path)
        for o in OPTION.finditer(run):
            in_runs.add(start + o.start())
            if not _known("--" + o.group(1), bool(o.group(2)), [path]):
                bad.append(f"'dualdob {path}' has no option --{o.group(1)}")
    for o in OPTION.finditer(text):
        if o.start() in in_runs:
            continue
        opt, prefix = "--" + o.group(1), bool(o.group(2))
        scope = (named + [command]) if command else list(TREE)
        if not _known(opt, prefix, scope):
            bad.append(f"{opt} is no option of " + (" / ".join(f"dualdob {c}" for c in scope) if command else
                                                     "any dualdob command"))
    return bad


def _module_command(path: Path) -> str | None:
    """The command a ``cli/cmd_X.py`` module defines (None for every other module)."""
    if path.parent.name == "cli" and path.name.startswith("cmd_"):
        return path.stem[4:].replace("_", "-")
    return None


def test_every_hint_names_a_command_and_options_that_exist():
    bad = []
    for path in sorted((ROOT / "dualdob").rglob("*.py")):
        mc = _module_command(path)
        assert mc is None or mc in TREE, path
        for line, text in _strings(path):
            for why in problems_of(text, mc):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {why}: {text[:120]!r}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("text,module,wrong", [
    ("no design given; run 'dualdob tune' or pass --design paper", "export", "--design is no option"),
    ("run 'dualdob tune --design paper'", None, "'dualdob tune' has no option --design"),
    ("try 'dualdob tunes'", None, "'dualdob tunes' is no command"),
    ("see `dualdob simulate sweeps`", None, "'dualdob simulate sweeps' is no subcommand"),
    ("run `dualdob identify sweep.h5 && dualdob tune --frf x`", None, "'dualdob tune' has no option --frf"),
    ("pass --no-such-option", None, "--no-such-option is no option of any"),
    ("widen the --nothing-* set", None, "--nothing is no option of any"),
])
def test_the_walk_finds_a_wrong_hint(text, module, wrong):
    """The check itself: each of these hints is wrong and is found (the walk could pass by
    finding nothing)."""
    got = problems_of(text, module)
    assert any(wrong in g for g in got), got


@pytest.mark.parametrize("text,module", [
    ("run 'dualdob tune', pass a design.json, or use --paper", "export"),
    ("re-run 'dualdob identify --platform FILE' to record it", None),
    ("increase --small-gain-margin or the --robust-* set", None),
    ("check them with 'dualdob platform check' or design them with 'dualdob platform init --design-loops'", None),
    ("dualdob analyze --design paper --freqs 1,2,3,10", None),
    ("dualdob reads sweep.h5; a dualdob sweep file", None),
    ("verify --json output whose settings the report reuses", "report"),
    ("timed by bench/bench_sim.py --stability-only", None),
])
def test_the_walk_passes_a_right_hint(text, module):
    assert problems_of(text, module) == []


#: Commands run on a file that is not there, and the command whose options their hint may name.
MISSING = [
    (("export", "missing.json"), "export"),
    (("verify", "missing.json"), "verify"),
    (("analyze", "--design", "missing.json"), "analyze"),
    (("report", "--design", "missing.json"), "report"),
    (("tune", "--model", "missing.json"), "tune"),
    (("report", "--model", "missing.json"), "report"),
]


@pytest.mark.parametrize("args,command", MISSING, ids=[" ".join(a[:2]) for a, _ in MISSING])
def test_a_missing_file_hint_names_the_commands_own_options(args, command, tmp_path, monkeypatch):
    """A message shared by several commands (a design or model file not found) is read with the
    command that printed it: an option it names outside a quoted command is that command's."""
    monkeypatch.chdir(tmp_path)
    r = run_cli_inprocess(*args)
    assert r.returncode == 2 and "missing.json" in r.stderr, (r.returncode, r.stderr)
    assert problems_of(r.stderr, command) == [], r.stderr
