"""The README stays true: its quoted figures and transcripts match what the code prints, and no
file of the repository names a path of one machine.

Tolerances (``scripts/readme.py`` FORMATS): half a unit of the last quoted digit plus 0.001, i.e.
0.051 dB for figures quoted to 0.1 dB... and 0.0051 for those quoted to 0.01. Transcript numbers
(``dualdob analyze``, deterministic) must agree to 0.5 % relative or 0.011 absolute; wall times
are not compared.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import run_cli_inprocess

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import readme as gen  # noqa: E402

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _in_process(args: list[str], cwd: Path):
    # the figures and the transcript are what the commands print, not how a process starts: run them
    # here, in ``cwd``
    return run_cli_inprocess(*args, cwd=cwd)


@pytest.fixture(scope="module")
def figures(tmp_path_factory, demo_output):
    # the generator's demo run is the session's (tests/conftest.py: the same command, reference
    # platform, seed 0, band 1-20 Hz, its --json summary); any other command runs here
    shared = ["demo", "-o", "out", *demo_output.ARGS, "--json"]
    asked: list[list[str]] = []

    def run(args: list[str], cwd: Path):
        asked.append(list(args))
        return demo_output.json if list(args) == shared else _in_process(args, cwd)

    figs = gen.compute_figures(tmp_path_factory.mktemp("figures"), run=run)
    # the generator's demo is the session's run: a change of its arguments would run a second demo here
    assert shared in asked and not [a for a in asked if a[0] == "demo" and a != shared], asked
    return figs


def test_every_quoted_figure_matches_a_fresh_run(figures):
    quoted = [(f.name, n, v) for f in DOCS for n, v in gen.quoted_figures(f.read_text())]
    assert len(quoted) >= 15, "the README lost its generated figures"
    bad = []
    for where, name, value in quoted:
        fmt, tol = gen.FORMATS[name]
        if abs(float(value) - figures[name]) > tol:
            bad.append(f"{where}: {name} quoted {value}, the code prints {fmt.format(figures[name])} (tolerance {tol})")
    assert not bad, "run `make readme`:\n" + "\n".join(bad)


def test_the_drift_check_can_fail(figures):
    """A figure typed by hand one unit off is caught."""
    text = "<!--f:tuned_band_average_db-->" + f"{figures['tuned_band_average_db'] + 0.1:+.2f}" + "<!--/f-->"
    (name, value), = gen.quoted_figures(text)
    assert abs(float(value) - figures[name]) > gen.FORMATS[name][1]


_NUM = re.compile(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?")


def _numbers(text: str) -> list[float]:
    return [float(x) for x in _NUM.findall(text)]


def test_analyze_transcript_matches_the_code(tmp_path):
    text = (ROOT / "README.md").read_text()
    blocks = list(gen.RUN_BLOCK.finditer(text))
    cmds = [m["cmd"] for m in blocks]
    assert {"dualdob demo -o out", "dualdob analyze --design paper --freqs 1,2,3,10"} <= set(cmds)
    m = next(m for m in blocks if m["cmd"].startswith("dualdob analyze"))
    quoted = m.group(0).split("```", 2)[1]
    fresh = gen._transcript(m["cmd"], tmp_path, run=_in_process)
    qa, fa = _numbers(quoted), _numbers(fresh)
    assert len(qa) == len(fa), "transcript layout changed: run `make readme`"
    for q, f in zip(qa, fa):
        assert abs(q - f) <= max(0.011, 5e-3 * abs(f)), f"README {q} vs code {f}: run `make readme`"


def test_demo_transcript_has_the_progress_lines():
    text = (ROOT / "README.md").read_text()
    m = next(m for m in gen.RUN_BLOCK.finditer(text) if m["cmd"] == "dualdob demo -o out")
    body = m.group(0)
    assert "[1/7] simulate" in body and "[7/7] HTML report" in body and "wrote: out/sweep.h5" in body


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
        names = [n for n in out.splitlines() if n]
    except (OSError, subprocess.CalledProcessError):
        names = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file() and ".venv" not in p.parts
                 and ".git" not in p.parts]
    return [ROOT / n for n in names if (ROOT / n).is_file()]


# Written in pieces so that this file does not match itself.
_MACHINE = re.compile("(?<![\\w.~])(" + "|".join(["/" + "work/", "/" + "home/", "/" + "Users/", "/" + "root/",
                                                   "/" + "tmp/", "[A-Z]:\\\\" + "Users"]) + ")")


def test_no_absolute_machine_paths_in_the_repository():
    bad = []
    for p in _tracked_files():
        try:
            text = p.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        for i, line in enumerate(text.splitlines(), 1):
            if _MACHINE.search(line):
                bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:120]}")
    assert not bad, "absolute machine paths:\n" + "\n".join(bad)


def test_machine_path_pattern_catches_one():
    assert _MACHINE.search("see " + "/" + "work/shared/data/real/x.dat")
    assert not _MACHINE.search("dualdob/data/reference_platform.toml and https://example.org" + "/" + "work/x")
