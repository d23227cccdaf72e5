"""``dualdob verify``: time-domain disturbance test of a design (paper Table 1 / Fig. 11)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import numpy as np

from dualdob.app import api
from dualdob.app.jittercheck import verify_jitter
from dualdob.designfile import load_design
from dualdob.discretize import discretize_design
from dualdob.errors import DesignFileError, SpecificationError
from dualdob.firmware import quantized_design
from dualdob.firmware.targets import DEFAULT_TARGET, TARGETS
from dualdob.platform import load_platform
from dualdob.plotting import check_image_path
from dualdob.psdfile import read_psd
from dualdob.sim.plots import STRUCTURE_LABELS as _LABELS
from dualdob.sim.plots import plot_errors
from dualdob.sim.progress import progress_reporter
from dualdob.sniff import expect
from dualdob.stages import stage

from .options import echo_json, json_option, platform_option
from .quantities import parse_freqs

__all__ = ["command", "VerifyOptions"]

_log = logging.getLogger("dualdob.verify")

_FORMATS = ("f64",) + tuple(TARGETS)
#: Coefficients of each firmware target as dualdob.firmware.quantized_design names them.
_COEFS = {"delta-f32": "ref32", "cmsis-f32": "f32", "cmsis-f64": "f64", "q31": "q31", "q15": "q15"}


def _discrete(platform, design, fmt: str):  # noqa: ANN001, ANN202 - thin CLI helper
    dd = discretize_design(platform, design)
    if fmt == "f64":
        return dd
    return quantized_design(dd, _COEFS[fmt])


@dataclass(frozen=True)
class VerifyOptions:
    """The options of ``dualdob verify`` that set up the runs.

    Attributes
    ----------
    freqs : str
        Disturbance frequencies [Hz], a comma list.
    amplitude : float
        Disturbance amplitude [rad].
    duration : float
        Simulated time per run [s].
    seed : int
        Noise seed (the first of ``runs`` with a PSD).
    no_noise, saturate, discrete : bool
        Noise-free sensors; clip and quantise u; run the firmware coefficients.
    fmt : str or None
        Coefficients of the discrete filters (None: f64, or the default target with ``discrete``).
    psd_path : str or None
        Random base motion with this spectrum instead of sinusoids.
    runs : int
        With ``psd_path``: the number of seeds.
    """

    freqs: str
    amplitude: float
    duration: float
    seed: int
    no_noise: bool
    saturate: bool
    discrete: bool
    fmt: str | None
    psd_path: str | None
    runs: int


@click.command("verify")
@click.argument("design_path", required=False, type=click.Path(dir_okay=False))
@click.option("--paper", is_flag=True, help="Verify the paper's design (Eqs. 39-40) of the platform.")
@platform_option
@click.option("--freqs", default="1,2,3,10", show_default=True, help="Disturbance frequencies [Hz].")
@click.option("--amplitude", type=float, default=1e-2, show_default=True, help="Disturbance amplitude [rad].")
@click.option("--duration", type=float, default=20.0, show_default=True,
              help="Simulated time per run [s]; the first half is discarded as transient.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Noise seed.")
@click.option("--no-noise", is_flag=True, help="Noise-free sensors.")
@click.option("--saturate", is_flag=True, help="Clip u at the platform's saturation_v and apply its DAC/ADC bits.")
@click.option("--discrete", is_flag=True,
              help=f"Run the exported firmware coefficients, quantised as exported (default: the {DEFAULT_TARGET} "
                   "target, the header's C reference in float). Without it the loop runs the f64 discretisation.")
@click.option("--format", "fmt", type=click.Choice(_FORMATS), default=None,
              help=f"[default: f64, or {DEFAULT_TARGET} with --discrete] Coefficients of the discrete filters: f64 = "
                   "the f64 discretisation; a firmware target (as 'dualdob export --firmware-format') = its "
                   "coefficients as exported: delta-f32 the _REF arrays rounded to float, cmsis-f32 the CMSIS f32 "
                   "arrays, cmsis-f64 the CMSIS f64 arrays (the f64 sections), q31/q15 the CMSIS fixed-point arrays "
                   "(coefficient rounding; arithmetic rounding is bounded in docs/firmware.md).")
@json_option
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Draw the error traces (paper Fig. 11) to this image.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--disturbance-psd", "psd_path", type=click.Path(dir_okay=False), default=None,
              help="Random base motion with this spectrum (CSV freq_hz, psd with a '# dualdob-psd: quantity = "
                   "base_angle|base_rate, unit = ...' header; docs/jitter.md) instead of sinusoids: prints the "
                   "simulated line-of-sight RMS beside the predicted jitter budget.")
@click.option("--runs", type=click.IntRange(min=1), default=4, show_default=True,
              help="With --disturbance-psd: seeds SEED, SEED+1, ... (independent base motion and noise).")
def command(design_path: str | None, paper: bool, platform_path: str | None, as_json: bool, plot_path: str | None,
            quiet: bool, **options: Any) -> None:
    """Residual line-of-sight error under sinusoidal base motion for NO-DOB, ACC-DOB and
    Dual-DOB (RMS and peak after transients), printed like the paper's Table 1.

    The design is DESIGN_PATH (a design.json), --paper, or ./design.json.

    \b
    Example:
      dualdob verify --paper
      dualdob verify design.json --freqs 1,2,3,10 --json
      dualdob verify --paper --discrete --format f64 --plot errors.png
      dualdob verify design.json --disturbance-psd base_rate.csv --runs 4
    """
    if paper and design_path:
        raise SpecificationError("give either a design.json path or --paper, not both")
    platform = load_platform(platform_path)
    if paper:
        design = platform.design("paper")
    else:
        path = design_path or "design.json"
        if not Path(path).exists():
            raise DesignFileError(f"{path}: design file not found; pass a design.json path or --paper"
                                  + ("" if design_path else " (or run `dualdob tune` here first)"))
        expect(path, {"design"}, "verify")

        design = load_design(path)
    o = VerifyOptions(**options)
    f = parse_freqs(o.freqs)
    if plot_path:
        check_image_path(plot_path)
    fmt = o.fmt or (DEFAULT_TARGET if o.discrete else "f64")
    psd = None
    if o.psd_path:
        expect(o.psd_path, {"table"}, "verify --disturbance-psd")
        psd = read_psd(o.psd_path)
        if plot_path or o.saturate:
            raise SpecificationError("--disturbance-psd runs the linear loop without traces; drop --plot/--saturate")
    dd = _discrete(platform, design, fmt) if fmt != "f64" else None
    if psd is not None:
        _jitter(platform, design, psd, dd, fmt, o, as_json, quiet)
        return
    duration, seed, no_noise, amplitude = o.duration, o.seed, o.no_noise, o.amplitude
    n_fast = int(round(duration * platform.rates.fast_hz)) if duration > 0 else 0
    with stage(_log, f"simulate {len(f)} disturbance frequencies x 3 structures, {duration:g} s each ({fmt} filters)"), \
            progress_reporter(3 * len(f) * n_fast, "verifying", quiet=quiet) as advance:
        res = api.verify(design, platform=platform, freqs_hz=f, amplitude=amplitude, duration_s=duration, seed=seed,
                         noise=not no_noise, discrete=dd, keep_traces=bool(plot_path), saturation=o.saturate,
                         quantization=o.saturate, progress=advance)
    res.settings["format"] = fmt
    if plot_path:
        with stage(_log, f"plot {plot_path}"):
            plot_errors(plot_path, res)
    if as_json:
        echo_json(res.to_json())
        return
    s = res.settings
    click.echo(f"platform {platform.name}; design '{design.name}'; amplitude {amplitude:g} rad; "
               f"{duration:g} s per run, analysed after {s['transient_s']:g} s; noise {'on' if not no_noise else 'off'}, "
               f"seed {seed}; filters {fmt}")
    click.echo(f"{'f [Hz]':>7} | {'RMS [urad]':^32} | {'peak [urad]':^32}")
    hdr = " ".join(f"{_LABELS[k]:>10}" for k in _LABELS)
    click.echo(f"{'':>7} | {hdr} | {hdr}")
    for row in res.rows:
        r = " ".join(f"{row.rms[k] * 1e6:10.4g}" for k in _LABELS)
        p = " ".join(f"{row.peak[k] * 1e6:10.4g}" for k in _LABELS)
        click.echo(f"{row.freq_hz:7.3g} | {r} | {p}")
    if plot_path:
        click.echo(f"wrote {plot_path}")


def _jitter(platform: Any, design: Any, psd: Any, dd: Any, fmt: str, o: VerifyOptions, as_json: bool,
            quiet: bool) -> None:
    """``verify --disturbance-psd``: simulated RMS beside the predicted budget."""
    seed, runs, duration, no_noise = o.seed, o.runs, o.duration, o.no_noise

    n_fast = int(round(duration * platform.rates.fast_hz)) if duration > 0 else 0
    seeds = list(range(seed, seed + runs))
    with progress_reporter(6 * runs * n_fast, "verifying (random base motion)", quiet=quiet) as advance:
        res = verify_jitter(platform, design, psd, seeds=seeds, duration_s=duration, noise=not no_noise,
                            discrete=dd, progress=advance)
    res.settings["format"] = fmt
    if as_json:
        echo_json(res.to_json())
        return
    s = res.settings
    lo, hi = psd.range_hz
    click.echo(f"platform {platform.name}; design '{design.name}'; base motion {psd.quantity} PSD {psd.source} "
               f"({lo:g}-{hi:g} Hz), random-phase multisine; {duration:g} s per run, analysed over the last "
               f"{s['window_s']:g} s; seeds {seeds[0]}..{seeds[-1]}; sensor white noise {'on' if not no_noise else 'off'}, "
               f"drifts off; filters {fmt}")
    click.echo(f"{'structure':<28} | {'predicted LOS RMS [urad]':^44} | {'simulated [urad]':^23} | {'disturbance only':^17}")
    click.echo(f"{'':<28} | {'total':>7} {'dist':>7} {'accel':>7} {'gyro':>7} {'ccd':>7}  | {'mean':>7} {'min-max':>15} |"
               f" {'pred':>7} {'sim':>8}")
    for row in res.rows:
        p = row.predicted
        m = np.array(row.measured_rad) * 1e6
        md = float(np.mean(row.measured_disturbance_rad)) * 1e6
        parts = " ".join(f"{p.parts_rad[k] * 1e6:7.3g}" for k in ("disturbance", "accel white", "gyro white", "ccd"))
        click.echo(f"{p.label:<28} | {p.total_rad * 1e6:7.3g} {parts}  | {m.mean():7.3g} {m.min():7.3g}-{m.max():<7.3g} |"
                   f" {p.parts_rad['disturbance'] * 1e6:7.3g} {md:8.3g}")
