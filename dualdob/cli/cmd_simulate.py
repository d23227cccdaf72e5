"""``dualdob simulate``: simulated experiments on a platform (``simulate sweep``)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import click

from dualdob.errors import SpecificationError
from dualdob.fleet.lot import LotSpreads, parse_outliers, simulate_lot
from dualdob.platform import load_platform
from dualdob.sim.experiments import SWEEP_EXCITATIONS, play_sweep, sweep_experiments
from dualdob.sim.progress import progress_reporter
from dualdob.stages import stage
from dualdob.sweepfile import read_sweep, write_sweep

from .options import platform_option
from .quantities import parse_band

__all__ = ["command"]


@click.group("simulate")
def command() -> None:
    """Simulate the platform: identification sweeps with ground truth.

    \b
    Example:
      dualdob simulate sweep -o sweep.h5 --seed 1
    """


@command.command("sweep")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default="sweep.h5", show_default=True,
              help="Sweep file to write (HDF5, schema dualdob.sweep v1).")
@platform_option
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the sensor noise.")
@click.option("--excitation", default="stepped-sine", show_default=True,
              help="stepped-sine, chirp or multisine, or FILE: a sweep-file skeleton from dualdob excite to play.")
@click.option("--saturation", is_flag=True, help="Clip the actuator command at the platform's saturation_v.")
@click.option("--accel-range", default=None,
              help="Acceleration sweep band, e.g. 1-1000Hz. [default: 1 Hz to 0.4 of the fast Nyquist frequency, "
                   "1-1000 Hz at 5 kHz]")
@click.option("--velocity-range", default=None,
              help="Velocity sweep band, e.g. 1-100Hz. [default: 1 Hz to a tenth of the acceleration default's top, "
                   "1-100 Hz at 5 kHz]")
@click.option("--accel-amplitude", type=float, default=1.0, show_default=True, help="Amplitude of u [V].")
@click.option("--velocity-amplitude", type=float, default=0.02, show_default=True, help="Amplitude of v [rad/s].")
@click.option("--duration", type=float, default=20.0, show_default=True,
              help="Chirp/multisine: length of each experiment [s].")
@click.option("--no-noise", is_flag=True, help="Noise-free sensors.")
@click.option("--quiet", is_flag=True, help="No progress bar and no summary line.")
def sweep(output: str, platform_path: str | None, seed: int, excitation: str, saturation: bool, accel_range: str | None,
          velocity_range: str | None, accel_amplitude: float, velocity_amplitude: float, duration: float, no_noise: bool,
          quiet: bool) -> None:
    """The paper's two experiments: u -> accelerometer (open loop, 1-1000 Hz at 5 kHz) and v -> gyro
    (acceleration and velocity loops closed, 1-100 Hz), with the simulation truth in /truth.

    \b
    Example:
      dualdob simulate sweep -o sweep.h5
      dualdob simulate sweep -o chirp.h5 --excitation chirp --duration 30 --seed 7
      dualdob simulate sweep -o rig.h5 --excitation ms.h5      (ms.h5 from dualdob excite -o ms)
    """
    skeleton = None
    if excitation not in SWEEP_EXCITATIONS:
        if not Path(excitation).is_file():
            raise SpecificationError(f"--excitation: {excitation!r} is neither one of {', '.join(SWEEP_EXCITATIONS)} nor "
                                     "a file; pass a kind or the .h5 skeleton written by dualdob excite")
        skeleton = read_sweep(excitation)
    elif saturation:
        raise SpecificationError("--saturation applies to a designed excitation: pass --excitation FILE (from dualdob "
                                 "excite)")

    folder = Path(output).parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise SpecificationError(f"-o {output}: folder {folder} does not exist or is not writable; choose another path")
    platform = load_platform(platform_path)
    ra = None if accel_range is None else parse_band(accel_range, "--accel-range")
    rv = None if velocity_range is None else parse_band(velocity_range, "--velocity-range")

    state = {"last": 0}
    with stage(logging.getLogger("dualdob.simulate"), f"simulate the two experiments ({excitation}, seed {seed})"), \
            progress_reporter(1000, "simulating sweep", quiet=quiet) as advance:
        def prog(done: int, total: int) -> None:
            now = int(1000 * done / total)
            advance(now - state["last"])
            state["last"] = now
        if skeleton is not None:
            sw = play_sweep(platform, skeleton, seed=seed, noise=not no_noise, saturation=saturation, progress=prog)
        else:
            sw = sweep_experiments(platform, excitation=excitation, seed=seed, noise=not no_noise,
                                   accel_range_hz=ra, velocity_range_hz=rv, accel_amplitude_v=accel_amplitude,
                                   velocity_amplitude=velocity_amplitude, duration_s=duration, progress=prog)
    write_sweep(output, sw)
    if not quiet and skeleton is not None:
        click.echo(f"wrote {output}: " + ", ".join(f"{n} {e.input.size / e.fs_hz:.1f} s" for n, e in sw.experiments.items())
                   + f" of {excitation} at {platform.rates.fast_hz:g} Hz (seed {seed}"
                   + (", actuator saturating" if saturation else "") + ")")
    elif not quiet:
        ea, ev = sw.experiments["acceleration"], sw.experiments["velocity"]
        click.echo(f"wrote {output}: acceleration {ea.input.size / ea.fs_hz:.1f} s, velocity "
                   f"{ev.input.size / ev.fs_hz:.1f} s at {ea.fs_hz:g} Hz ({excitation}, seed {seed})")


@command.command("fleet")
@click.option("--units", "n_units", type=click.IntRange(min=1), required=True, help="Units in the lot.")
@click.option("-o", "--output", "output", type=click.Path(file_okay=False), default="sweeps", show_default=True,
              help="Folder for <unit>.h5 and manifest.json (created; must not hold a lot already).")
@platform_option
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Lot seed; each unit's seeds are spawned from it and recorded in the manifest.")
@click.option("--outlier", "outliers", multiple=True,
              help="Plant a defect: cracked-flexure (wn -30 %, xi x3) or loose-mirror (Ka -40 %), optionally "
                   "on unit INDEX (cracked-flexure:3); repeatable.")
@click.option("--spread-ka", type=float, default=0.03, show_default=True, help="Relative (log-normal) spread of Ka.")
@click.option("--spread-wn", type=float, default=0.02, show_default=True, help="... of wn.")
@click.option("--spread-xi", type=float, default=0.05, show_default=True, help="... of xi.")
@click.option("--spread-ta", type=float, default=0.05, show_default=True, help="... of Ta.")
@click.option("--late-probability", type=float, default=0.1, show_default=True,
              help="Probability of one more CCD latency frame.")
@click.option("--quiet", is_flag=True, help="No progress bar and no summary line.")
def fleet(n_units: int, output: str, platform_path: str | None, seed: int, outliers: tuple[str, ...], spread_ka: float,
          spread_wn: float, spread_xi: float, spread_ta: float, late_probability: float, quiet: bool) -> None:
    """A synthetic production lot: one sweep per unit, each unit's Ka, wn, xi, Ta and latency drawn
    from the stated spreads, ground truth and seeds in manifest.json.

    \b
    Example:
      dualdob simulate fleet --units 20 -o sweeps
      dualdob simulate fleet --units 20 --outlier cracked-flexure:7 --outlier loose-mirror -o sweeps
    """

    spreads = LotSpreads(spread_ka, spread_wn, spread_xi, spread_ta, late_probability)
    spreads.validate()
    planted = parse_outliers(outliers, n_units, seed)
    platform = load_platform(platform_path)
    out = Path(output)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SpecificationError(f"-o {output}: {'is a file' if not out.is_dir() else 'the folder is not empty'}; "
                                 "choose a new folder for the lot")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SpecificationError(f"-o {output}: cannot create the folder ({exc.strerror}); choose a writable path") from None
    with progress_reporter(n_units, "simulating lot", quiet=quiet) as advance:
        man = simulate_lot(platform, out, n_units, seed=seed, spreads=spreads, outliers=planted, progress=advance)
    if not quiet:
        kinds = ", ".join(f"{u.name} {u.outlier}" for u in man.units if u.outlier) or "none"
        click.echo(f"wrote {n_units} sweeps and {out / 'manifest.json'} (seed {seed}; outliers: {kinds})")
