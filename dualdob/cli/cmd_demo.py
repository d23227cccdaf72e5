"""``dualdob demo``: the whole pipeline on the bundled reference platform, with a summary."""

from __future__ import annotations

import sys

import click
import numpy as np

from dualdob.app.demo import DEMO_FREQS_HZ, improvement_db, run_demo
from dualdob.firmware.export import export_notes
from dualdob.platform import load_platform
from dualdob.sim.plots import STRUCTURE_LABELS
from dualdob.tuning.problem import N_BAND

from .optionnames import in_flags, running_names
from .options import echo_json, json_option, platform_option
from .quantities import parse_band

__all__ = ["command"]


class _Steps:
    """One progress line per stage on stderr ("[2/7] identify Ga and Gp ... 0.4 s")."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet

    def __call__(self, i: int, n: int, what: str, seconds: float | None) -> None:
        if self.quiet:
            return
        if seconds is None:
            click.echo(f"[{i}/{n}] {what} ...", err=True, nl=not sys.stderr.isatty())
        else:
            click.echo(f" {seconds:.1f} s" if sys.stderr.isatty() else f"      done in {seconds:.1f} s", err=True)


@click.command("demo")
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default="out", show_default=True,
              help="Folder for every file the pipeline writes (created if missing).")
@platform_option
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the simulated sweep and the verify runs.")
@click.option("--band", default="1-20Hz", show_default=True, help="Tuning band LOW-HIGH with unit (e.g. 1-20Hz, 0.5-2kHz).")
@click.option("--quiet", is_flag=True, help="No progress lines on stderr.")
@json_option
def command(out_dir: str, platform_path: str | None, seed: int, band: str, quiet: bool, as_json: bool) -> None:
    """Simulate the sweeps -> identify -> tune -> verify -> export -> report, and summarise.

    \b
    Example:
      dualdob demo -o out
      dualdob demo --platform my_platform.toml -o out_mine
    """
    band_hz = parse_band(band, "--band")
    platform = load_platform(platform_path)
    steps = _Steps(quiet)
    run = run_demo(platform, out_dir, seed=seed, band_hz=band_hz, on_stage=steps, name=running_names())
    ident, tuned, ver, ver_paper, exp, sweep = run.ident, run.tuned, run.verified, run.verified_paper, run.export, run.sweep
    paths = run.files

    # ------------------------------------------------------------------ summary
    fr = np.array(DEMO_FREQS_HZ)
    ti, tavg, tmax = improvement_db(platform, tuned.design, fr, band_hz)
    has_paper = "paper" in platform.designs
    pi, pavg, pmax = improvement_db(platform, platform.design("paper"), fr, band_hz) if has_paper else (None, None, None)
    if as_json:
        echo_json({
            "platform": platform.source, "seed": seed, "band_hz": list(band_hz),
            "identified": {k: {"value": p.value, "unit": p.unit, "ci95": p.ci95, "truth": sweep.truth.get(k)}
                           for k, p in ident.model.Ga.params.items()},
            "improvement_db": {"freq_hz": fr.tolist(), "tuned": ti.tolist(), "tuned_band_average": tavg,
                               "tuned_worst_in_band": tmax,
                               **({"paper": pi.tolist(), "paper_band_average": pavg, "paper_worst_in_band": pmax}
                                  if has_paper else {})},
            "verify": ver.to_json(), "verify_paper": ver_paper.to_json() if ver_paper else None,
            "files": [str(p) for p in paths], "wall_s": run.wall_s, "stage_s": run.stage_s,
        })
        return
    echo = click.echo
    echo(f"dualdob demo on platform '{platform.name}' (seed {seed}), {run.wall_s:.1f} s")
    echo("")
    echo("identified Ga~ (95 % interval) beside the simulation's truth:")
    truth = sweep.truth
    for k, p in ident.model.Ga.params.items():
        ci = f"[{p.ci95[0]:.5g}, {p.ci95[1]:.5g}]" if p.ci95 else "(fixed)"
        t = truth.get(k)
        echo(f"  {k:3s} = {p.value:<12.6g} {p.unit:10s} {ci:28s} truth {t:.6g}" if t is not None else
             f"  {k:3s} = {p.value:<12.6g} {p.unit:10s} {ci}")
    if ident.model.Gp is not None:
        gp = ident.model.Gp
        echo("identified Gp~: " + ", ".join(f"{k} = {p.value:.4g} {p.unit}" for k, p in gp.params.items()))
    for wmsg in ident.identification.warnings:
        echo(f"  note: {in_flags(wmsg)}")
    for wmsg in export_notes(exp):     # the CMSIS arrays left out: one line, not one per array
        click.echo(f"dualdob: warning: {in_flags(wmsg)}", err=True)
    echo("")
    echo("rejection improvement over three loops, 20log10|E_dual/E_0| [dB] (negative is better), on the simulated")
    echo(f"platform's true plant, each design with its own Ga~, Gp~ (the paper's: the platform file's); band: {N_BAND} "
         "log-spaced points:")
    echo(f"  {'design':8s} " + " ".join(f"{v:>7g} Hz" for v in fr) + "   band average   worst in band")
    echo(f"  {'tuned':8s} " + " ".join(f"{v:10.2f}" for v in ti) + f"   {tavg:12.2f}   {tmax:13.2f}")
    if has_paper:
        echo(f"  {'paper':8s} " + " ".join(f"{v:10.2f}" for v in pi) + f"   {pavg:12.2f}   {pmax:13.2f}")
    echo("")
    echo("time-domain residual line-of-sight error, RMS [urad] (10 mrad base disturbance, noise on):")
    keys = list(STRUCTURE_LABELS)
    echo("  f [Hz] | " + " ".join(f"{STRUCTURE_LABELS[k]:>9}" for k in keys) + (" | Dual (paper)" if ver_paper else ""))
    for i, r in enumerate(ver.rows):
        line = f"  {r.freq_hz:6g} | " + " ".join(f"{r.rms[k] * 1e6:9.2f}" for k in keys)
        if ver_paper:
            line += f" | {ver_paper.rows[i].rms['dual_dob'] * 1e6:12.2f}"
        echo(line)
    echo("")
    echo(f"firmware: {len(exp.filters)} filters, {sum(ef.num_stages for ef in exp.filters)} biquad stages "
         f"({', '.join(ef.key for ef in exp.filters)})")
    echo("wrote: " + ", ".join(str(p) for p in paths))
