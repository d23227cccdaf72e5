"""``dualdob fleet``: a production lot through identify -> tune -> verify -> export on Dask (``fleet run``)."""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from dualdob.atomic import write_json_atomic
from dualdob.cli.optionnames import fleet_stage_names
from dualdob.errors import DualdobInputError, SpecificationError
from dualdob.fleet.inputs import check_output_folder, discover_units
from dualdob.fleet.record import UnitOptions
from dualdob.fleet.runner import run_fleet
from dualdob.fleet.summary import lot_outlier_report, write_csv, write_html
from dualdob.platform import load_platform
from dualdob.tuning.runoptions import RunOptions

from .options import platform_option
from .quantities import parse_band, parse_freqs, parse_quantity

__all__ = ["command", "FleetRunOptions"]

#: The options' defaults are the record's (one place for them).
_DEFAULTS = UnitOptions()


@click.group("fleet")
def command() -> None:
    """Calibrate a production lot: every unit's sweep identified, tuned, verified and exported, in parallel.

    \b
    Example:
      dualdob simulate fleet --units 20 --outlier cracked-flexure -o sweeps
      dualdob fleet run sweeps -o fleet
    """


def _progress(quiet: bool, total: int):  # type: ignore[no-untyped-def]
    """``progress(done, failed, remaining)``: a bar on a terminal, else nothing (the summary line says it all)."""
    if quiet or not sys.stderr.isatty():
        return lambda done, failed, remaining: None, lambda: None
    bar = click.progressbar(length=total, label="units", file=sys.stderr,
                            show_pos=True, item_show_func=lambda s: s).__enter__()
    state = {"n": 0}

    def update(done: int, failed: int, remaining: int) -> None:
        n = done + failed
        bar.update(n - state["n"], f"done {done}, failed {failed}, remaining {remaining}")
        state["n"] = n

    return update, lambda: bar.__exit__(None, None, None)


@dataclass(frozen=True)
class FleetRunOptions:
    """The options of ``dualdob fleet run`` that set what each unit runs and how the lot is judged.

    Attributes
    ----------
    band : str
        Design band (``1-20Hz``).
    starts : int
        Starts of each unit's tune.
    budget_s : float
        Each unit's tune budget [s].
    do_verify : bool
        Verify each design in the time domain.
    verify_freqs, verify_duration : str
        The verification's frequencies and run length (texts with units).
    formats : str
        Firmware formats, a comma list.
    gp_form : str
        Structure of each unit's Gp~.
    identify_only : bool
        Identify, and stop there.
    workers : int or None
        Local worker processes (None: one per core).
    alpha : float
        Outlier test's level.
    connect_timeout : str
        Connection and handshake limit of a ``--scheduler`` (a time).
    """

    band: str
    starts: int
    budget_s: float
    do_verify: bool
    verify_freqs: str
    verify_duration: str
    formats: str
    gp_form: str
    identify_only: bool
    workers: int | None
    alpha: float
    connect_timeout: str


def _unit_options(o: FleetRunOptions) -> tuple[UnitOptions, float]:
    """Every unit's options and the connect timeout [s], the options checked."""
    lo, hi = parse_band(o.band, "--band")
    run_options = RunOptions(starts=o.starts, budget_s=o.budget_s)
    run_options.validate()
    if o.workers is not None and o.workers < 1:
        raise SpecificationError(f"--workers: {o.workers} must be at least 1")
    if not (0 < o.alpha < 1):
        raise SpecificationError(f"--alpha: {o.alpha:g} must lie in (0, 1), e.g. 0.01")
    timeout = parse_quantity(o.connect_timeout, "time", "--connect-timeout")
    vf = [float(f) for f in parse_freqs(o.verify_freqs, "--verify-freqs")]
    vd = parse_quantity(o.verify_duration, "time", "--verify-duration")
    fmts = tuple(f.strip() for f in o.formats.split(",") if f.strip())
    bad = [f for f in fmts if f not in ("f32", "q31", "q15")]
    if bad or not fmts:
        raise SpecificationError(f"--format: {','.join(bad) or o.formats!r} unknown; use f32, q31 and/or q15")
    return (UnitOptions(band_hz=(lo, hi), run=run_options, verify=o.do_verify, verify_freqs_hz=tuple(vf),
                        verify_duration_s=vd, formats=fmts, gp_form=o.gp_form, identify_only=o.identify_only, seed=0),
            timeout)


def _echo_run(n_units: int, res: Any, report: Any, alpha: float, out: Path) -> None:
    """The printout of ``fleet run``: passed and failed units, the outliers, the files written."""
    failed = res.failed
    click.echo(f"{n_units} units: {n_units - len(failed)} passed, {len(failed)} failed "
               f"({len(res.ran)} run, {len(res.skipped)} already complete) in {res.wall_s:.1f} s")
    for name in sorted(failed):
        click.echo(f"  failed {name}: {res.records[name].reason}")
    if math.isfinite(report.threshold_d2):
        click.echo(f"outliers (d^2 > {report.threshold_d2:.3g}, alpha {alpha:g}): "
                   + (", ".join(report.outliers) if report.outliers else "none"))
    else:
        click.echo(f"outliers: {report.note}")
    click.echo(f"wrote {out / 'fleet.csv'}, {out / 'fleet.html'}, {out / 'outliers.json'}")


@command.command("run")
@click.argument("input_dir", type=click.Path(file_okay=True, dir_okay=True))
@click.option("-o", "--output", "output", type=click.Path(), default="fleet", show_default=True,
              help="Output folder: <unit>/model.json, design.json, dualdob_coeffs.h, unit.json; fleet.csv, fleet.html.")
@platform_option
@click.option("--band", default=f"{_DEFAULTS.band_hz[0]:g}-{_DEFAULTS.band_hz[1]:g}Hz", show_default=True,
              help="Design band of every unit's tune.")
@click.option("--starts", type=int, default=_DEFAULTS.run.starts, show_default=True, help="Local refinements of each unit's tune.")
@click.option("--budget-s", type=float, default=_DEFAULTS.run.budget_s, show_default=True, help="Safety cap on each unit's tune [s].")
@click.option("--verify/--no-verify", "do_verify", default=False, show_default=True,
              help="Also run each unit's time-domain verification (verify.json).")
@click.option("--verify-freqs", default=",".join(f"{f:g}" for f in _DEFAULTS.verify_freqs_hz), show_default=True,
              help="Verification frequencies [Hz].")
@click.option("--verify-duration", default=f"{_DEFAULTS.verify_duration_s:g}s", show_default=True,
              help="Verification run length per frequency.")
@click.option("--format", "formats", default=",".join(_DEFAULTS.formats), show_default=True, help="Header formats (f32, q31, q15).")
@click.option("--gp-form", type=click.Choice(["lag2", "resonant", "auto"]), default=_DEFAULTS.gp_form, show_default=True,
              help="Form of each unit's Gp~ (auto: chosen by BIC as by 'identify --gp-form auto').")
@click.option("--identify-only", is_flag=True, help="Identify every unit and find the outliers; no tune or export.")
@click.option("--workers", type=int, default=None, help="Worker processes of the local cluster [default: one per core].")
@click.option("--scheduler", default=None, help="Address of an existing Dask scheduler (tcp://HOST:PORT) instead "
                                                "of a local cluster.")
@click.option("--connect-timeout", default="10s", show_default=True,
              help="Give up on --scheduler after this long (connection and Dask's handshake).")
@click.option("--alpha", type=float, default=0.01, show_default=True,
              help="Outliers: probability that a lot without a defect shows a false outlier.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def run(input_dir: str, output: str, platform_path: str | None, scheduler: str | None, quiet: bool,
        **fields: Any) -> None:
    """Identify, tune, (verify) and export every unit of INPUT_DIR (one <unit>.h5 sweep each) on Dask.

    A rerun skips the units whose outputs are complete and whose sweep, platform and
    options are unchanged (content hash), so a killed run resumes. A unit whose file or
    fit fails is reported with its reason and the others go on. Exit status: 0 every unit
    passed, 1 some failed, 2 bad options or input folder.

    \b
    Example:
      dualdob fleet run sweeps -o fleet
      dualdob fleet run sweeps -o fleet --workers 2 --verify
      dualdob fleet run sweeps -o fleet --scheduler tcp://10.0.0.5:8786
    """
    o = FleetRunOptions(**fields)
    options, timeout = _unit_options(o)
    workers, alpha, identify_only, do_verify = o.workers, o.alpha, o.identify_only, o.do_verify
    lo, hi = options.band_hz
    vf = options.verify_freqs_hz
    platform = load_platform(platform_path)          # a bad platform file is refused before any work
    if vf and max(vf) >= platform.rates.nyquist_hz:
        raise SpecificationError(f"--verify-freqs: {max(vf):g} Hz is at or above the fast Nyquist frequency")
    units = discover_units(input_dir, output)

    created = not Path(output).exists()
    out = check_output_folder(output)
    n_workers = workers or os.cpu_count() or 1
    update, close = _progress(quiet, len(units))
    try:
        res = run_fleet(units, out, platform_path=platform_path, options=options, workers=n_workers,
                        option_names=fleet_stage_names,
                        scheduler=scheduler, connect_timeout_s=timeout, progress=update)
    except DualdobInputError:
        if created and not any(out.iterdir()):   # refused before any unit ran: leave nothing behind
            out.rmdir()
        raise
    finally:
        close()
    report = lot_outlier_report(res.records, alpha=alpha)

    facts = [f"Input {input_dir}; platform {platform.name}; band {lo:g}-{hi:g} Hz; "
             f"{'identify only' if identify_only else 'identify, tune' + (', verify' if do_verify else '') + ', export'}.",
             f"This run: {len(res.ran)} unit(s) run, {len(res.skipped)} already complete, on "
             f"{'scheduler ' + scheduler if scheduler else f'a local cluster of {res.workers or n_workers} worker process(es)'}"
             f", {res.wall_s:.1f} s."]
    write_csv(out / "fleet.csv", res.records, report)
    write_html(out / "fleet.html", res.records, report, title=f"dualdob fleet: {len(units)} units", facts=facts)
    write_json_atomic(out / "outliers.json", report.to_dict())
    _echo_run(len(units), res, report, alpha, out)
    if res.failed:
        sys.exit(1)   # some units failed (each with its reason above); 2 is kept for bad input
