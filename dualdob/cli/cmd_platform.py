"""``dualdob platform``: write a platform file for a rig (``init``) and check one (``check``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import click

from dualdob.app.platforminit import InitRequest, build_platform
from dualdob.atomic import write_text_atomic
from dualdob.errors import SpecificationError
from dualdob.loops.diskmargin import BREAK_POINTS
from dualdob.loops.loopdesign import LOOPS, loop_summary
from dualdob.modelfile import load_model
from dualdob.platform import controllers_hash, load_platform, reference_platform_path
from dualdob.platformtoml import format_rational
from dualdob.sniff import expect

from .options import echo_json, json_option, platform_option, shown_path
from .quantities import parse_quantity, parse_transfer

__all__ = ["command", "InitOptions"]

#: Noise options -> SensorNoise field.
_NOISE_OPTIONS = {
    "accel_noise_density": "--accel-noise-density",
    "accel_bias_instability": "--accel-bias-random-walk",
    "gyro_arw": "--gyro-arw",
    "gyro_bias_instability": "--gyro-bias-random-walk",
    "ccd_noise_rms": "--ccd-noise-rms",
}


@click.group("platform")
def command() -> None:
    """Describe a rig once: write a platform file (init), check one (check).

    \b
    Examples:
      dualdob platform init --from model.json --fast-hz 2000 --ccd-hz 50 --ccd-latency-frames 1 --design-loops -o rig.toml
      dualdob platform init --from model.json --fast-hz 5000 --ccd-hz 100 --ccd-latency-frames 2 \\
          --ca "107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))" --cv "[200, 1000] / [1, 1]" --cp "5 (3.8 s + 1)/(s + 1)"
      dualdob platform check rig.toml
    """


def _summary_lines(summary: Any, targets: dict[str, float] | None, gm_db: float, pm_deg: float) -> list[str]:
    out = ["three loops (no observers), nominal plant:",
           "  loop           target [Hz]   crossover [Hz]" if targets else "  loop           crossover [Hz]"]
    for k in LOOPS:
        t = f"{targets[k]:>11.4g}   " if targets else ""
        x = summary.crossovers_hz[k]
        out.append(f"  {k:<14} {t}{x:>14.4g}" if math.isfinite(x) else f"  {k:<14} {t}{'none':>14}")
    out.append(f"  balanced disk margins (goal {gm_db:g} dB / {pm_deg:g} deg at each break point):")
    for p in BREAK_POINTS:
        m = summary.margins[p]
        ok = m.gain_margin_db >= gm_db and m.phase_margin_deg >= pm_deg
        out.append(f"    {p:<4} {m.gain_margin_db:6.2f} dB  {m.phase_margin_deg:5.1f} deg  at {m.freq_hz:8.4g} Hz"
                   f"  {'ok' if ok else 'BELOW GOAL'}")
    verdict = "stable" if summary.stable else "UNSTABLE"
    out.append(f"  multi-rate loop: {verdict} (spectral radius {summary.spectral_radius:.6g} per CCD frame)")
    return out


def _positive(value: float | None, option: str) -> float | None:
    if value is None:
        return None
    if not (math.isfinite(value) and value >= 0):
        raise SpecificationError(f"{option}: {value!r} must be a finite number >= 0")
    return float(value)


def _plant(model_path: str | None, ga_text: str | None,
           gp_text: str | None) -> tuple[Any, Any, float, float, str, dict[str, Any] | None]:
    """``(Ga, Gp, Ga dead time [s], Gp dead time [s], where they come from, the model file's platform stamp)``."""
    if model_path and (ga_text or gp_text):
        raise SpecificationError("give the plant once: --from model.json or --ga/--gp, not both")
    if gp_text and not ga_text:
        raise SpecificationError("--gp needs --ga (or --from model.json for both)")
    if not model_path:
        if not ga_text:
            return None, None, 0.0, 0.0, "--ga", None
        return (parse_transfer(ga_text, "--ga"), parse_transfer(gp_text, "--gp") if gp_text else None, 0.0, 0.0,
                "--ga", None)
    expect(model_path, {"model"}, "platform init --from")
    mf = load_model(model_path)
    if mf.Ga is None:
        raise SpecificationError(f"{model_path}: holds no Ga model; identify the acceleration experiment "
                                 "('dualdob identify') or give --ga")
    ga_delay = float(mf.Ga.dead_time_s)
    if mf.Gp is None:
        return mf.Ga.tf, None, ga_delay, 0.0, model_path, mf.platform
    return mf.Ga.tf, mf.Gp.tf, ga_delay, float(mf.Gp.delay_s), model_path, mf.platform


_CROSSOVER_OPTIONS = {"acceleration": "--crossover-a", "velocity": "--crossover-v", "position": "--crossover-p"}


def _crossovers(design_loops: bool, texts: dict[str, str | None]) -> dict[str, float]:
    """The stated crossovers [Hz] by loop (only with --design-loops)."""
    xo: dict[str, float] = {}
    for loop, text in texts.items():
        opt = _CROSSOVER_OPTIONS[loop]
        if text is not None:
            if not design_loops:
                raise SpecificationError(f"{opt} states a crossover to design for; add --design-loops")
            xo[loop] = parse_quantity(text, "frequency", opt)
    return xo


def _echo_init(res: Any, output: str, pname: str, source: str, notes: list[str]) -> None:
    """The printout of ``platform init``: the file, the controllers, the loops' summary and the notes."""
    r = res.platform.rates
    click.echo(f"wrote {output}: platform '{pname}', {r.fast_hz:g} Hz / {r.ccd_hz:g} Hz, CCD latency "
               f"{r.ccd_latency_frames} frame(s); plant from {source}")
    for k in ("Ca", "Cv", "Cp"):
        click.echo(f"  {k} = {format_rational(getattr(res.platform, k), 5)}")
    for line in _summary_lines(res.summary, None if res.design is None else res.design.targets_hz, 6.0, 30.0):
        click.echo(line)
    for n in res.notes + notes:
        click.echo(f"note: {n}")


@dataclass(frozen=True)
class InitOptions:
    """The options of ``dualdob platform init`` that describe the rig, as given (texts with units unparsed).

    Attributes
    ----------
    model_path, ga_text, gp_text : str or None
        The plant: ``--from`` model.json, or ``--ga`` (and ``--gp``) transfer functions.
    fast_hz, ccd_hz : str
        The rates (``2kHz``, ``50Hz``).
    latency : int
        CCD latency [whole frames].
    ca_text, cv_text, cp_text : str or None
        The rig's controllers.
    design_loops : bool
        Design the controllers for the crossovers instead.
    crossover_a, crossover_v, crossover_p : str or None
        The crossovers (None: the defaults).
    accel_noise_density, accel_bias_random_walk, gyro_arw, gyro_bias_random_walk, ccd_noise_rms : float or None
        Sensor noise (None: the reference platform's, marked DEFAULT).
    """

    model_path: str | None
    ga_text: str | None
    gp_text: str | None
    fast_hz: str
    ccd_hz: str
    latency: int
    ca_text: str | None
    cv_text: str | None
    cp_text: str | None
    design_loops: bool
    crossover_a: str | None
    crossover_v: str | None
    crossover_p: str | None
    accel_noise_density: float | None
    accel_bias_random_walk: float | None
    gyro_arw: float | None
    gyro_bias_random_walk: float | None
    ccd_noise_rms: float | None


@command.command("init")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default="platform.toml", show_default=True,
              help="Platform file to write.")
@click.option("--name", default=None, help="Platform name (default: the output file's stem).")
@click.option("--description", default=None, help="One line on the rig and where its plant comes from.")
@click.option("--from", "model_path", type=click.Path(dir_okay=False), default=None,
              help="model.json from 'dualdob identify': its Ga~ (and Gp~ where identified) describe the plant.")
@click.option("--ga", "ga_text", default=None, help="Ga~ as a transfer function instead of --from, e.g. \"2 s^2/(s^2 + 30 s + 1700)\".")
@click.option("--gp", "gp_text", default=None, help="Gp~ with --ga (default: derived from Ga~, Ca, Cv).")
@click.option("--fast-hz", "fast_hz", required=True, help="Rate of the accelerometer, gyro and fast loops, e.g. 2kHz.")
@click.option("--ccd-hz", "ccd_hz", required=True, help="CCD frame rate (fast-hz / ccd-hz a whole number), e.g. 50Hz.")
@click.option("--ccd-latency-frames", "latency", type=int, required=True, help="CCD latency [whole frames].")
@click.option("--ca", "ca_text", default=None,
              help="Acceleration-loop controller, e.g. \"107 (0.0003 s + 1) / ((0.67 s + 1)(0.00019 s + 1))\".")
@click.option("--cv", "cv_text", default=None,
              help="Velocity-loop controller (with its sensor scale factor), e.g. \"[200, 1000] / [1, 1]\".")
@click.option("--cp", "cp_text", default=None, help="Position-loop controller, e.g. \"5 (3.8 s + 1)/(s + 1)\".")
@click.option("--design-loops", is_flag=True, help="Design Ca, Cv, Cp for the crossovers below (disk margins >= 6 dB / 30 deg).")
@click.option("--crossover-a", default=None, help="Acceleration-loop crossover (default fast-hz/50).")
@click.option("--crossover-v", default=None, help="Velocity-loop crossover (default fast-hz/125, at least 4x the position one).")
@click.option("--crossover-p", default=None, help="Position-loop crossover (default ccd-hz/40).")
@click.option("--accel-noise-density", type=float, default=None, help="Accelerometer white noise [(rad/s^2)/sqrt(Hz)].")
@click.option("--accel-bias-random-walk", type=float, default=None, help="Accelerometer bias random walk [(rad/s^2)/sqrt(s)].")
@click.option("--gyro-arw", type=float, default=None, help="Gyro angle random walk [(rad/s)/sqrt(Hz)].")
@click.option("--gyro-bias-random-walk", type=float, default=None, help="Gyro bias random walk [(rad/s)/sqrt(s)].")
@click.option("--ccd-noise-rms", type=float, default=None, help="CCD centroid noise per frame [rad rms].")
@json_option
def init(output: str, name: str | None, description: str | None, as_json: bool, **options: Any) -> None:
    """Write a commented platform file (TOML, with units) for a rig.

    The plant comes from an identified model (--from model.json) or transfer functions (--ga,
    --gp); the controllers are the rig's own (--ca, --cv, --cp, in the syntax of the examples or
    num/den lists "[b1, b0] / [a1, a0]") or designed for stated crossovers (--design-loops).
    Sensor noise not given is the reference platform's, marked DEFAULT in the file. The three
    loops are checked in the exact multi-rate loop before anything is written.

    \b
    Example:
      dualdob platform init --from model.json --fast-hz 2kHz --ccd-hz 50 --ccd-latency-frames 1 --design-loops -o rig.toml
    """
    o = InitOptions(**options)
    model_path = o.model_path
    Ga, Gp, ga_delay, gp_delay, source, stamp = _plant(model_path, o.ga_text, o.gp_text)
    notes: list[str] = []
    ctl_text = {"Ca": o.ca_text, "Cv": o.cv_text, "Cp": o.cp_text}
    ctl = {k: parse_transfer(v, f"--{k.lower()}") for k, v in ctl_text.items() if v is not None}
    xo = _crossovers(o.design_loops, {"acceleration": o.crossover_a, "velocity": o.crossover_v,
                                      "position": o.crossover_p})
    given = {"accel_noise_density": o.accel_noise_density, "accel_bias_instability": o.accel_bias_random_walk,
             "gyro_arw": o.gyro_arw, "gyro_bias_instability": o.gyro_bias_random_walk, "ccd_noise_rms": o.ccd_noise_rms}
    noise = {k: v for k, v in ((k, _positive(v, _NOISE_OPTIONS[k])) for k, v in given.items()) if v is not None}
    pname = name or Path(output).stem
    req = InitRequest(name=pname, fast_hz=parse_quantity(o.fast_hz, "frequency", "--fast-hz"),
                      ccd_hz=parse_quantity(o.ccd_hz, "frequency", "--ccd-hz"), ccd_latency_frames=o.latency, Ga=Ga,
                      Gp=Gp, plant_source=source, Gp_delay_s=gp_delay, Ga_delay_s=ga_delay, controllers=ctl,
                      controller_text={k: v for k, v in ctl_text.items() if v}, design=o.design_loops, crossovers_hz=xo,
                      noise=noise, description=description or "")
    res = build_platform(req)
    if Gp is not None and stamp is not None:
        if stamp.get("controllers_hash") != controllers_hash(res.platform):
            # the identified Gp~ ran through the controllers of the rig's old platform: with other
            # controllers it no longer describes the velocity loop; derive it from Ga~ instead
            res = build_platform(replace(req, Gp=None, Gp_delay_s=0.0))
            notes.append(f"the identified Gp~ of {model_path} was measured through platform '{stamp.get('name')}''s "
                         "controllers; with these controllers it is derived from Ga~ and Ca, Cv instead")
    write_text_atomic(output, res.text)
    load_platform(output)           # what was written reads back (the loader's own checks)
    if stamp is not None and stamp.get("controllers_hash") != controllers_hash(res.platform):
        notes.append(f"{model_path} was identified with other controllers: tune on this platform's own models with "
                     f"'dualdob tune --model platform --platform {output}'")
    if as_json:
        echo_json({"output": output, "name": pname, "summary": res.summary.to_dict(),
                   "targets_hz": None if res.design is None else res.design.targets_hz,
                   "controllers_hash": controllers_hash(res.platform), "notes": res.notes + notes})
        return
    _echo_init(res, output, pname, source, notes)


@command.command("check")
@click.argument("platform_file", type=click.Path(dir_okay=False), required=False)
@platform_option
@json_option
def check(platform_file: str | None, platform_path: str | None, as_json: bool) -> None:
    """Validate a platform file (FILE or --platform FILE; default the bundled reference) and print
    its three loops' crossovers and margins.

    Checks what the loader checks (every block proper and stable, units, rates a whole
    multiple), then the three loops without observers in the exact multi-rate loop: an unstable
    loop is an error (exit 2). Margins below 6 dB / 30 deg are reported, not refused.

    \b
    Example:
      dualdob platform check dualdob/data/gimbal_platform.toml
    """
    if platform_file and platform_path and platform_file != platform_path:
        raise SpecificationError(f"two platform files given ({platform_file} and --platform {platform_path}); give one")
    platform_file = platform_file or platform_path or str(reference_platform_path())
    expect(platform_file, {"platform"}, "platform check")
    p = load_platform(platform_file)
    s = loop_summary(p)
    if not s.stable:
        raise SpecificationError(f"{platform_file}: the three loops (no observers) are unstable in the multi-rate loop "
                                 f"(spectral radius {s.spectral_radius:.4g} per CCD frame); change controllers Ca, Cv, Cp "
                                 "or design them with 'dualdob platform init --design-loops'")
    if as_json:
        echo_json({"platform": p.name, "file": platform_file, "controllers_hash": controllers_hash(p), **s.to_dict()})
        return
    r = p.rates
    click.echo(f"{shown_path(platform_file)}: platform '{p.name}', {r.fast_hz:g} Hz / {r.ccd_hz:g} Hz "
               f"({r.ratio} fast steps per frame), CCD latency {r.ccd_latency_frames} frame(s) "
               f"(loop delay {1e3 * p.delay_s:.4g} ms); every block proper and stable; controllers {controllers_hash(p)}")
    for line in _summary_lines(s, None, 6.0, 30.0):
        click.echo(line)
