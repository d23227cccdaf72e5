"""Regenerate the README's transcripts and quoted figures from real runs (``make readme``).

Two kinds of generated text, both in place:

* transcript blocks: a fenced block between ``<!-- readme:run CMD -->`` and ``<!-- /readme:run -->``
  is replaced by ``$ CMD`` and what the command printed (stdout and stderr, as a terminal shows
  them), run in a scratch folder with ``dualdob`` of this checkout;
* benchmark blocks: a fenced block between ``<!-- readme:bench NAME -->`` and ``<!-- /readme:bench -->``
  is replaced by ``bench/results/NAME.txt``, which ``make bench`` writes (the machine and every
  figure the script printed): timings are the machine's, so they are recorded, not recomputed;
* quoted figures: ``<!--f:NAME-->VALUE<!--/f-->`` gets the value of figure NAME from
  :func:`compute_figures` (tune and demo runs of the reference platform), in the format the
  README quotes it. ``tests/test_readme.py`` recomputes them and fails on drift.

Usage: ``python scripts/readme.py [--check] [FILES...]`` (default README.md and docs/*.md).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN_BLOCK = re.compile(r"(<!-- readme:run (?P<cmd>[^\n]+?) -->\n)```[^\n]*\n.*?```\n(?=<!-- /readme:run -->)", re.S)
BENCH_BLOCK = re.compile(r"(<!-- readme:bench (?P<name>[\w.-]+) -->\n)```[^\n]*\n.*?```\n(?=<!-- /readme:bench -->)",
                         re.S)
BENCH_RESULTS = ROOT / "bench" / "results"
FIGURE = re.compile(r"<!--f:(?P<name>[\w.]+)-->(?P<value>.*?)<!--/f-->")

#: name -> (format, tolerance). The tolerance is what the drift test allows between the quoted
#: value and a fresh run: half a unit of the last quoted digit plus the run-to-run spread (the
#: tuner is deterministic; the figures depend only on the code).
FORMATS = {
    "tuned_band_average_db": ("{:+.2f}", 0.051), "tuned_worst_db": ("{:+.2f}", 0.051),
    "tuned_worst_hz": ("{:.1f}", 0.051),
    "paper_band_average_db": ("{:+.2f}", 0.051), "paper_worst_db": ("{:+.2f}", 0.051),
    "paper_worst_hz": ("{:.1f}", 0.051),
    "noise_tuned_urad": ("{:.2f}", 0.0051), "noise_three_loops_urad": ("{:.2f}", 0.0051),
    "noise_paper_urad": ("{:.2f}", 0.0051), "noise_increase_db": ("{:+.2f}", 0.0051),
    "noise0_band_average_db": ("{:+.2f}", 0.051), "noise0_increase_db": ("{:+.2f}", 0.0051),
    "demo_tuned_band_average_db": ("{:+.2f}", 0.0051), "demo_tuned_worst_db": ("{:+.2f}", 0.0051),
    "demo_paper_band_average_db": ("{:+.2f}", 0.0051), "demo_paper_worst_db": ("{:+.2f}", 0.0051),
    "demo_dual_rms_min_urad": ("{:.1f}", 0.051), "demo_dual_rms_max_urad": ("{:.1f}", 0.051),
}


def find_real_data() -> Path | None:
    """The folder of the shared real data sets (``shared/data/real`` beside a parent of this checkout)."""
    env = os.environ.get("DUALDOB_REAL_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    for parent in ROOT.parents:
        cand = parent / "shared" / "data" / "real"
        if cand.is_dir():
            return cand
    return None


def _dualdob(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "120", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", "dualdob", *args], cwd=cwd, capture_output=True, text=True, env=env)


def _json(args: list[str], cwd: Path, run: Callable = _dualdob) -> dict:
    r = run([*args, "--json"], cwd)
    if r.returncode != 0:
        raise RuntimeError(f"dualdob {' '.join(args)}: {r.stderr}")
    return json.loads(r.stdout)


def compute_figures(cwd: Path | None = None, *, run: Callable = _dualdob) -> dict[str, float]:
    """The README's quoted figures, from runs of this checkout on the reference platform.

    Parameters
    ----------
    cwd : Path, optional
        Folder the runs write their files into (default: a temporary one).
    run : callable, optional
        ``run(args, cwd)`` runs ``dualdob ARGS`` in ``cwd`` and returns an object with
        ``returncode``, ``stdout`` and ``stderr``; default a fresh ``python -m dualdob`` process.
        The tests pass an in-process runner: the figures are the same, the start-up is not repeated.

    Returns
    -------
    dict
        Figure name -> value, in the unit its name says (dB, Hz, urad).
    """
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(cwd or tmp)
        t = _json(["tune", "--model", "platform", "-o", "t.json"], d, run)
        t0 = _json(["tune", "--model", "platform", "--max-noise-increase-db", "0", "-o", "t0.json"], d, run)
        demo = _json(["demo", "-o", "out", "--quiet"], d, run)
    ob, pn = t["objective"], t["predicted_noise"]
    imp = demo["improvement_db"]
    dual = [r["rms"]["dual_dob"] * 1e6 for r in demo["verify"]["rows"]]
    return {
        "tuned_band_average_db": ob["band_average_db"], "tuned_worst_db": ob["worst_inband_db"],
        "tuned_worst_hz": ob["worst_inband_freq_hz"],
        "paper_band_average_db": ob["paper_design"]["band_average_db"],
        "paper_worst_db": ob["paper_design"]["worst_inband_db"], "paper_worst_hz": ob["paper_design"]["worst_inband_freq_hz"],
        "noise_tuned_urad": pn["tuned"]["rms_urad"], "noise_three_loops_urad": pn["three_loops"]["rms_urad"],
        "noise_paper_urad": pn["paper_design"]["rms_urad"], "noise_increase_db": pn["increase_db"],
        "noise0_band_average_db": t0["objective"]["band_average_db"], "noise0_increase_db": t0["predicted_noise"]["increase_db"],
        "demo_tuned_band_average_db": imp["tuned_band_average"], "demo_tuned_worst_db": imp["tuned_worst_in_band"],
        "demo_paper_band_average_db": imp["paper_band_average"], "demo_paper_worst_db": imp["paper_worst_in_band"],
        "demo_dual_rms_min_urad": min(dual), "demo_dual_rms_max_urad": max(dual),
    }


def quoted_figures(text: str) -> list[tuple[str, str]]:
    """``(name, quoted value)`` of every generated figure in ``text``."""
    return [(m["name"], m["value"]) for m in FIGURE.finditer(text)]


def _transcript(cmd: str, scratch: Path, run: Callable = _dualdob) -> str | None:
    """``$ CMD`` and what it printed, run in ``scratch`` by ``run`` (as for :func:`compute_figures`);
    ``None`` when it names a real data file that is not at hand."""
    args = shlex.split(cmd)
    if args[0] != "dualdob":
        raise ValueError(f"readme:run {cmd!r}: only dualdob commands are run")
    real = find_real_data()
    for a in args:   # a real data file named by its bare name is copied in from the shared data sets
        if a.endswith(".dat") and not (scratch / a).exists():
            src = next(real.rglob(a), None) if real else None
            if src is None:
                return None
            shutil.copy(src, scratch / a)
    r = run(args[1:], scratch)
    if r.returncode != 0:
        raise RuntimeError(f"{cmd}: exit {r.returncode}: {r.stderr}")
    out = (r.stderr + r.stdout) if args[1] == "demo" else (r.stdout + r.stderr)
    return f"$ {cmd}\n{out.rstrip()}\n"


def regenerate(text: str, figures: dict[str, float] | None, scratch: Path) -> str:
    def run(m: re.Match) -> str:
        body = _transcript(m["cmd"], scratch)
        if body is None:
            return m.group(0)
        return f"{m.group(1)}```\n{body}```\n"

    def bench(m: re.Match) -> str:
        f = BENCH_RESULTS / f"{m['name']}.txt"
        if not f.is_file():
            return m.group(0)
        return f"{m.group(1)}```\n{f.read_text().rstrip()}\n```\n"

    text = RUN_BLOCK.sub(run, text)
    text = BENCH_BLOCK.sub(bench, text)
    if figures is not None:
        text = FIGURE.sub(lambda m: f"<!--f:{m['name']}-->{FORMATS[m['name']][0].format(figures[m['name']])}<!--/f-->",
                          text)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--check", action="store_true", help="exit 1 if a file would change")
    a = ap.parse_args()
    files = a.files or [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    figures = compute_figures()
    changed = []
    with tempfile.TemporaryDirectory(prefix="dualdob-readme-") as tmp:
        for f in files:
            old = f.read_text()
            if "readme:run" not in old and "readme:bench" not in old and "<!--f:" not in old:
                continue
            new = regenerate(old, figures, Path(tmp))
            if new != old:
                changed.append(f)
                if not a.check:
                    f.write_text(new)
    for f in changed:
        print(f"{'would update' if a.check else 'updated'} {f.relative_to(ROOT)}")
    return 1 if (a.check and changed) else 0


if __name__ == "__main__":
    sys.exit(main())
