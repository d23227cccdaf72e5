"""``dualdob simulate``: simulated experiments on a platform (``simulate sweep``)."""

from __future__ import annotations

import click

from dualdob.platform import load_platform

from .options import platform_option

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
              help="stepped-sine, chirp or multisine.")
@click.option("--accel-range", default="1-1000", show_default=True, help="Acceleration sweep band, e.g. 1-1000Hz.")
@click.option("--velocity-range", default="1-100", show_default=True, help="Velocity sweep band, e.g. 1-100Hz.")
@click.option("--accel-amplitude", type=float, default=1.0, show_default=True, help="Amplitude of u [V].")
@click.option("--velocity-amplitude", type=float, default=0.02, show_default=True, help="Amplitude of v [rad/s].")
@click.option("--duration", type=float, default=20.0, show_default=True,
              help="Chirp/multisine: length of each experiment [s].")
@click.option("--no-noise", is_flag=True, help="Noise-free sensors.")
@click.option("--quiet", is_flag=True, help="No progress bar and no summary line.")
def sweep(output: str, platform_path: str | None, seed: int, excitation: str, accel_range: str, velocity_range: str,
          accel_amplitude: float, velocity_amplitude: float, duration: float, no_noise: bool, quiet: bool) -> None:
    """The paper's two experiments: u -> accelerometer (open loop, 1-1000 Hz) and v -> gyro
    (acceleration and velocity loops closed, 1-100 Hz), with the simulation truth in /truth.

    \b
    Example:
      dualdob simulate sweep -o sweep.h5
      dualdob simulate sweep -o chirp.h5 --excitation chirp --duration 30 --seed 7
    """
    from dualdob.errors import SpecificationError
    from dualdob.sim.experiments import SWEEP_EXCITATIONS, sweep_experiments
    from dualdob.sim.progress import progress_reporter
    from dualdob.sweepfile import write_sweep

    from .quantities import parse_band

    if excitation not in SWEEP_EXCITATIONS:
        raise SpecificationError(f"--excitation: {excitation!r} is unknown; use one of {', '.join(SWEEP_EXCITATIONS)}")
    import os
    from pathlib import Path

    folder = Path(output).parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise SpecificationError(f"-o {output}: folder {folder} does not exist or is not writable; choose another path")
    platform = load_platform(platform_path)
    ra, rv = parse_band(accel_range, "--accel-range"), parse_band(velocity_range, "--velocity-range")
    import logging

    from dualdob.stages import stage

    state = {"last": 0}
    with stage(logging.getLogger("dualdob.simulate"), f"simulate the two experiments ({excitation}, seed {seed})"), \
            progress_reporter(1000, "simulating sweep", quiet=quiet) as advance:
        def prog(done: int, total: int) -> None:
            now = int(1000 * done / total)
            advance(now - state["last"])
            state["last"] = now
        sw = sweep_experiments(platform, excitation=excitation, seed=seed, noise=not no_noise,
                               accel_range_hz=ra, velocity_range_hz=rv, accel_amplitude_v=accel_amplitude,
                               velocity_amplitude=velocity_amplitude, duration_s=duration, progress=prog)
    write_sweep(output, sw)
    if not quiet:
        ea, ev = sw.experiments["acceleration"], sw.experiments["velocity"]
        click.echo(f"wrote {output}: acceleration {ea.input.size / ea.fs_hz:.1f} s, velocity "
                   f"{ev.input.size / ev.fs_hz:.1f} s at {ea.fs_hz:g} Hz ({excitation}, seed {seed})")
