"""``dualdob demo``: the whole pipeline on the bundled reference platform, with a summary."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from .options import echo_json, json_option, platform_option

__all__ = ["command"]


class _Steps:
    """One progress line per step on stderr ("[2/7] identify ... 0.4 s")."""

    def __init__(self, n: int, quiet: bool) -> None:
        self.n, self.i, self.quiet, self.t0 = n, 0, quiet, time.perf_counter()

    def start(self, what: str) -> None:
        self.i += 1
        self.t = time.perf_counter()
        if not self.quiet:
            click.echo(f"[{self.i}/{self.n}] {what} ...", err=True, nl=not sys.stderr.isatty())

    def done(self) -> None:
        if not self.quiet:
            msg = f" {time.perf_counter() - self.t:.1f} s"
            click.echo(msg if sys.stderr.isatty() else f"      done in{msg}", err=True)


@click.command("demo")
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False), default="out", show_default=True,
              help="Folder for every file the pipeline writes (created if missing).")
@platform_option
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the simulated sweep and the verify runs.")
@click.option("--band", default="1-20Hz", show_default=True, help="Tuning band.")
@click.option("--quiet", is_flag=True, help="No progress lines on stderr.")
@json_option
def command(out_dir: str, platform_path: str | None, seed: int, band: str, quiet: bool, as_json: bool) -> None:
    """Simulate the sweeps -> identify -> tune -> verify -> export -> report, and summarise.

    \b
    Example:
      dualdob demo -o out
      dualdob demo --platform my_platform.toml -o out_mine
    """
    import numpy as np

    import dualdob.api as dd
    from dualdob.atomic import write_json_atomic, write_text_atomic
    from dualdob.modelfile import write_model
    from dualdob.platform import load_platform
    from dualdob.plotting import plot_rejection
    from dualdob.report import ReportInputs, build_report
    from dualdob.sim.plots import STRUCTURE_LABELS, plot_errors
    from dualdob.sysid.plot import plot_fit
    from dualdob.tuning.loops import LoopBlocks, hz_to_rad, loop_response

    from .quantities import parse_band

    band_hz = parse_band(band, "--band")
    platform = load_platform(platform_path)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from dualdob.errors import DualdobInputError

        raise DualdobInputError(f"-o {out_dir}: cannot create the folder ({exc.strerror})") from None
    steps = _Steps(7, quiet)
    paths: list[Path] = []

    steps.start("simulate the swept-sine experiments (acceleration 1-1000 Hz, velocity 1-100 Hz)")
    sweep = dd.simulate_sweep(platform, seed=seed, path=out / "sweep.h5")
    paths.append(out / "sweep.h5")
    steps.done()

    steps.start("identify Ga and Gp")
    ident = dd.identify(sweep, platform=platform)
    write_model(out / "model.json", ident.model)
    plot_fit(out / "fit.png", ident.identification)
    paths += [out / "model.json", out / "fit.png"]
    steps.done()

    steps.start(f"tune Cfa and Cfp over {band_hz[0]:g}-{band_hz[1]:g} Hz")
    tuned = dd.tune(ident.model, platform=platform, band_hz=band_hz, path=out / "design.json")
    paths.append(out / "design.json")
    steps.done()

    steps.start("verify in the multi-rate time-domain simulation")
    freqs = [1.0, 2.0, 3.0, 10.0]
    from dualdob.sim import verify

    ver = verify(platform, tuned.design, freqs, amplitude=1e-2, duration_s=20.0, seed=seed, keep_traces=True)
    ver_paper = verify(platform, platform.design("paper"), freqs, amplitude=1e-2, duration_s=20.0, seed=seed) \
        if "paper" in platform.designs else None
    write_json_atomic(out / "verify.json", ver.to_json())
    plot_errors(out / "errors.png", ver)
    paths += [out / "verify.json", out / "errors.png"]
    steps.done()

    steps.start("export the observers to a C header")
    # "warn": the demo shows the figures of every realisation even where export would refuse
    exp = dd.export(tuned.design, platform=platform, path=out / "dualdob_coeffs.h", on_inexact="warn")
    for w_line in exp.warnings:
        click.echo(f"dualdob: warning: {w_line}", err=True)
    paths.append(out / "dualdob_coeffs.h")
    steps.done()

    steps.start("rejection figure")
    f = np.geomspace(0.1, min(500.0, platform.rates.fast_hz / 2 * 0.9), 600)
    w = hz_to_rad(f)
    rt = loop_response(LoopBlocks.from_platform(platform, tuned.design), w)
    curves = [("three loops (NO-DOB)", rt.E0, {"color": "k"}),
              ("ACC-DOB (tuned)", rt.Eacc, {"color": "tab:blue"}), ("Dual-DOB (tuned)", rt.Edual, {"color": "tab:red"})]
    accs = [("tuned", rt.Da)]
    if "paper" in platform.designs:
        rp = loop_response(LoopBlocks.from_platform(platform, platform.design("paper")), w)
        curves.append(("Dual-DOB (paper)", rp.Edual, {"color": "tab:red", "ls": "--"}))
        accs.append(("paper", rp.Da))
    plot_rejection(out / "rejection.png", f, curves, accs, band_hz=band_hz, title="Disturbance rejection, tuned vs paper")
    paths.append(out / "rejection.png")
    steps.done()

    steps.start("HTML report")
    vset = {**ver.settings, "freqs_hz": freqs}
    html = build_report(ReportInputs(platform=platform, model=ident.model, truth=sweep.truth, design=tuned.design,
                                     design_doc=tuned.document, verify_settings=vset))
    write_text_atomic(out / "report.html", html)
    paths.append(out / "report.html")
    steps.done()

    # ------------------------------------------------------------------ summary
    fb = np.geomspace(band_hz[0], band_hz[1], 200)
    fr = np.array([1.0, 2.0, 3.0, 10.0])

    def improvement(d):  # noqa: ANN001, ANN202
        r = loop_response(LoopBlocks.from_platform(platform, d), hz_to_rad(np.concatenate([fr, fb])))
        x = 20 * np.log10(np.abs(r.Edual / r.E0))
        return x[: fr.size], float(x[fr.size:].mean()), float(x[fr.size:].max())

    ti, tavg, tmax = improvement(tuned.design)
    has_paper = "paper" in platform.designs
    pi, pavg, pmax = improvement(platform.design("paper")) if has_paper else (None, None, None)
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
            "files": [str(p) for p in paths], "wall_s": time.perf_counter() - steps.t0,
        })
        return
    echo = click.echo
    echo(f"dualdob demo on platform '{platform.name}' (seed {seed}), {time.perf_counter() - steps.t0:.1f} s")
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
        echo(f"  note: {wmsg}")
    echo("")
    echo("rejection improvement over three loops, 20log10|E_dual/E_0| [dB], true plant (negative is better):")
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
