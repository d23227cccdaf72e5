"""docs/experiment.md's walk-through stays true: it holds the generator's commands in order, and a
fresh run of its design and nonlinear-distortion steps prints what it quotes.

Oracle: the commands themselves, run now as ``docs/experiment_examples.py``'s ``run`` (the
generator of the quoted text) runs them, but in this process: the same command line in the same
kind of scratch folder, its stdout with trailing blanks stripped, a failure an error (the quoted
text is what the commands print, not how a process starts). Tolerance: every run is seeded, so on one machine each printed
number repeats to its last digit; the numbers must agree to 0.5 % relative (as the README's
transcript check, tests/test_readme.py) or half a unit of the quoted last digit, whichever is
larger, leaving room for another BLAS or scipy's L-BFGS taking a different path.
"""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

import pytest

from .conftest import run_cli_inprocess

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))
import experiment_examples as gen  # noqa: E402

BLOCK = re.compile(r"```\n\$ (?P<cmd>[^\n]+)\n(?P<out>.*?)\n```", re.S)
_NUM = re.compile(r"(?<![\w.])[-+]?\d+(?:\.(?P<dec>\d+))?(?:e(?P<exp>[-+]?\d+))?")
#: The steps re-run here: the design of step 1 and the distortion steps (step 6), a few seconds each.
FRESH = ("dualdob excite --band 1-1000Hz --df 1Hz --lines log:60 --periods 8 --amplitude 1 -o ms",
         "dualdob excite odd-odd", "dualdob simulate sweep --excitation oo.h5", "dualdob identify sat.h5",
         "dualdob identify lin.h5")


def _quoted() -> dict[str, str]:
    doc = (ROOT / "docs" / "experiment.md").read_text()
    walk = doc[doc.index(gen.BEGIN):doc.index(gen.END)]
    return {m["cmd"]: m["out"] for m in BLOCK.finditer(walk)}


def _numbers(text: str) -> list[tuple[float, float]]:
    """Each number with half a unit of its last printed digit."""
    out = []
    for m in _NUM.finditer(text):
        half = 0.5 * 10.0 ** (-len(m["dec"] or "") + int(m["exp"] or 0))
        out.append((float(m.group(0)), half))
    return out


def test_the_walk_through_holds_the_generators_commands_in_order():
    quoted = list(_quoted())
    assert quoted == [cmd for _, cmd, _ in gen.STEPS if cmd], "run `.venv/bin/python docs/experiment_examples.py`"


def _run_here(cmd: str, d: Path) -> str:
    """``gen.run(cmd, d)`` in this process: what the command prints on stdout, stripped at the end."""
    args = shlex.split(cmd)
    assert args[0] == "dualdob", cmd
    r = run_cli_inprocess(*args[1:], cwd=d)
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stderr}"
    return r.stdout.rstrip()


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    d = tmp_path_factory.mktemp("walk")
    out = {}
    for _, cmd, _ in gen.STEPS:
        if cmd and cmd.startswith(FRESH):
            out[cmd] = _run_here(cmd, d)
    return out


def test_a_fresh_run_prints_the_quoted_transcript(fresh):
    quoted = _quoted()
    assert len(fresh) == 6
    for cmd, now in fresh.items():
        was = quoted[cmd]
        # the words are the same (a changed line is a changed layout: regenerate the page)
        assert _NUM.sub("#", was) == _NUM.sub("#", now), f"{cmd}: layout changed; run docs/experiment_examples.py"
        for (q, half), (f, _) in zip(_numbers(was), _numbers(now)):
            assert abs(q - f) <= max(half, 5e-3 * abs(f)), f"{cmd}: quoted {q}, the code prints {f}"


def test_the_quoted_distortion_lines_say_saturated_and_linear(fresh):
    # the page's point: the saturating rig's odd empty lines stand above the noise, the linear one's do not
    sat = next(ln for ln in fresh["dualdob identify sat.h5 -o sat.json"].splitlines() if "empty lines" in ln)
    lin = next(ln for ln in fresh["dualdob identify lin.h5 -o lin.json"].splitlines() if "empty lines" in ln)
    assert sat.endswith("-> distortion dominates") and lin.endswith("-> noise dominates")
