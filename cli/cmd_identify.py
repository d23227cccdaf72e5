"""``dualdob identify``: FRFs and fits of Ga~ and Gp~ from a sweep file, CSV time series or FRF text."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import numpy as np

from dualdob.errors import SpecificationError

from .options import echo_json, json_option, platform_option
from .quantities import parse_band, parse_quantity

__all__ = ["command"]

_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: str) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == _HDF5_MAGIC
    except OSError:
        return False


@click.command("identify")
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", default="model.json", show_default=True, type=click.Path(dir_okay=False),
              help="Where to write model.json.")
@click.option("--plot", "plot_path", default=None, type=click.Path(dir_okay=False),
              help="Write Bode plots of data (2-sigma bars) and fits, with residuals, to this image.")
@json_option
@platform_option
@click.option("--frf", "is_frf", is_flag=True,
              help="INPUT is an FRF table: freq_hz, re, im[, coherence[, variance]].")
@click.option("--fs", "fs_hz", type=float, default=None, help="Sampling rate of a CSV/ASCII time series [Hz] (required there); with --frf, for --sampling zoh.")
@click.option("--input-col", default="0", show_default=True, help="CSV: input column (0-based index or header name).")
@click.option("--output-col", default="1", show_default=True, help="CSV: output column (0-based index or header name).")
@click.option("--experiment", type=click.Choice(["acceleration", "velocity"]), default="acceleration", show_default=True,
              help="CSV/FRF: which object the data measure (acceleration: u -> a; velocity: v -> w).")
@click.option("--excitation", type=click.Choice(["chirp", "multisine", "noise"]), default="noise", show_default=True,
              help="CSV: how the input was generated.")
@click.option("--period", "period_samples", type=int, default=None,
              help="Period of a periodic excitation [samples]: periodic DFT estimator instead of H1.")
@click.option("--band-ga", default=None, help="Fit band of Ga~, e.g. 1-200Hz (default: all usable lines).")
@click.option("--band-gp", default=None, help="Fit band of Gp~, e.g. 1-100Hz (default: all usable lines).")
@click.option("--fix-ta", "fix_ta", default=None, help="Fix Ta instead of fitting it: a time, e.g. 0.35ms (bare number: s).")
@click.option("--fit-gain", is_flag=True, help="Fit a gain K in Gp~.")
@click.option("--fit-delay", is_flag=True, help="Fit a dead time in Gp~.")
@click.option("--coherence-min", type=float, default=0.5, show_default=True, help="Exclude H1 lines with lower coherence.")
@click.option("--sampling", type=click.Choice(["auto", "zoh", "none"]), default="auto", show_default=True,
              help="Fit Ga~ through a zero-order hold at the data's fs (zoh) or as continuous (none); "
                   "auto: zoh for sweep-file time series, none for CSV and FRF input.")
@click.option("--crosscheck-tol", type=float, default=0.10, show_default=True,
              help="Relative disagreement of the velocity cross-check that triggers a warning.")
def command(input_path: str, output: str, plot_path: str | None, as_json: bool, platform_path: str | None, is_frf: bool,
            fs_hz: float | None, input_col: str, output_col: str, experiment: str, excitation: str,
            period_samples: int | None, band_ga: str | None, band_gp: str | None, fix_ta: str | None,
            fit_gain: bool, fit_delay: bool, coherence_min: float, sampling: str, crosscheck_tol: float) -> None:
    """Estimate FRFs and fit Ga~ and Gp~ in the paper's forms, with 95 % intervals.

    INPUT is a dualdob.sweep HDF5 file (sweep.h5), a CSV/ASCII time series (with --fs),
    or an FRF table (with --frf). Writes model.json (schema dualdob.model v1).

    \b
    Example:
      dualdob identify sweep.h5 -o model.json --plot fit.png
      dualdob identify data.csv --fs 5000 --input-col 0 --output-col 1 --experiment acceleration
      dualdob identify frf.csv --frf --experiment acceleration --band-ga 1-200Hz
      dualdob identify robot_arm.dat --fs 100 --excitation multisine --period 1024 --band-ga 5-7
    """
    from dualdob.modelfile import write_model
    from dualdob.platform import load_platform
    from dualdob.sweepfile import EXPERIMENTS, Experiment, SweepFile, read_sweep
    from dualdob.sysid import identify, read_csv_timeseries, read_frf_text

    if plot_path:
        from dualdob.plotting import check_image_path

        check_image_path(plot_path)
    bga = None if band_ga is None else parse_band(band_ga, "--band-ga")
    bgp = None if band_gp is None else parse_band(band_gp, "--band-gp")
    if not (0 <= coherence_min < 1):
        raise SpecificationError(f"--coherence-min: {coherence_min!r} must lie in [0, 1)")
    if not (crosscheck_tol > 0):
        raise SpecificationError(f"--crosscheck-tol: {crosscheck_tol!r} must be positive")
    fix_ta_s = None if fix_ta is None else parse_quantity(fix_ta, "time", "--fix-ta", allow_zero=True)
    if period_samples is not None and period_samples < 4:
        raise SpecificationError(f"--period: {period_samples} samples is too short (at least 4)")
    assumptions: dict[str, Any] = {}
    if is_frf:
        frf = read_frf_text(input_path)
        _, iu, _, ou = EXPERIMENTS[experiment]
        if sampling == "zoh" and fs_hz is None:
            raise SpecificationError("--sampling zoh with --frf needs --fs (the sample rate the FRF was measured at, Hz)")
        sweep = SweepFile({experiment: Experiment(experiment, fs_hz, "", frf=frf, input_units=iu, output_units=ou)},
                          source=input_path)
    elif _is_hdf5(input_path) or Path(input_path).suffix.lower() in (".h5", ".hdf5", ".hdf"):
        sweep = read_sweep(input_path)
    else:
        def col(c: str) -> int | str:
            return int(c) if c.lstrip("-").isdigit() else c
        e = read_csv_timeseries(input_path, fs_hz, col(input_col), col(output_col), experiment, excitation=excitation)
        sweep = SweepFile({experiment: e}, source=input_path)
        assumptions["fs_hz"] = f"{fs_hz:g} Hz, given with --fs (a text file carries no sample rate)"
        if sampling == "auto":
            sampling = "none"
    platform = load_platform(platform_path)
    res = identify(sweep, platform=platform, band_ga_hz=bga, band_gp_hz=bgp, fit_gain=fit_gain, fit_delay=fit_delay,
                   fix_ta_s=fix_ta_s, sampling=sampling,
                   coherence_min=coherence_min, period_samples=period_samples, crosscheck_tol=crosscheck_tol,
                   assumptions=assumptions)
    if plot_path:
        from dualdob.sysid.plot import plot_fit

        plot_fit(plot_path, res)
    write_model(output, res.model)
    if as_json:
        from dualdob.modelfile import MODEL_SCHEMA
        doc = {"schema": MODEL_SCHEMA, "output": output, "warnings": res.warnings}
        for n in ("Ga", "Gp"):
            m = getattr(res.model, n)
            if m is not None:
                j = m.to_json()
                j.pop("frf", None)
                j.pop("lines_used", None)
                doc[n] = j
        doc["diagnostics"] = dict(res.model.diagnostics)
        echo_json(doc)
        return
    click.echo(f"source {sweep.source}; platform {platform.name}")
    for name, E in res.frf.items():
        click.echo(f"{name}: {E.method}, {E.freq_hz.size} lines, {len(E.excluded)} excluded")
        for ex in list(E.excluded)[:5]:
            click.echo(f"    excluded {ex['freq_hz']:.4g} Hz: {ex['reason']}")
        if len(E.excluded) > 5:
            click.echo(f"    ... {len(E.excluded) - 5} more in {output}")
    for n in ("Ga", "Gp"):
        m = getattr(res.model, n)
        if m is None:
            continue
        q = m.quality
        click.echo(f"{n}~ = {m.form}   (band {q['fit_band_hz'][0]:.4g}-{q['fit_band_hz'][1]:.4g} Hz, "
                   f"{len(m.lines_used)} lines, chi2/dof {q['chi2_per_dof']:.3g})")
        for k, p in m.params.items():
            ci = "fixed" if p.ci95 is None else f"95% [{p.ci95[0]:.5g}, {p.ci95[1]:.5g}]"
            extra = "  (see note)" if p.note else ""
            click.echo(f"    {k:5s} = {p.value:<12.6g} {p.unit:10s} {ci}{extra}")
            if n == "Ga" and k == "wn":
                click.echo(f"            ({p.value / (2 * np.pi):.5g} Hz)")
    if res.cross_check is not None:
        cc = res.cross_check
        click.echo(f"cross-check (velocity object from Ga~, Ca, Cv vs measured): max {100 * cc.max_rel_error:.2f} % "
                   f"at {cc.worst_freq_hz:.3g} Hz, rms {100 * cc.rms_rel_error:.2f} % -> {'OK' if cc.ok else 'WARNING'}")
    for w in res.warnings:
        click.echo(f"warning: {w}")
    click.echo(f"wrote {output}" + (f" and {plot_path}" if plot_path else ""))
