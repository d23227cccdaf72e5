"""``dualdob excite``: design the excitation a rig plays, write it for the player, the firmware and
``identify``, and (``--plan``) predict how precisely it will measure the model."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import click
import numpy as np

from dualdob import __version__
from dualdob.errors import SpecificationError
from dualdob.excite import design as dz
from dualdob.excite import writers
from dualdob.excite.design import shaped_amplitudes
from dualdob.excite.lines import DEFAULT_LINES, line_grid
from dualdob.modelfile import load_model
from dualdob.platform import load_platform
from dualdob.psdfile import read_psd
from dualdob.sweepfile import EXPERIMENTS

from .options import echo_json, json_option, platform_option
from .quantities import parse_band, parse_quantity

__all__ = ["command", "ExciteRequest"]

_FORMATS = ("csv", "mat", "h", "h5")
_DEFAULT_BAND = {"acceleration": (1.0, 1000.0), "velocity": (1.0, 100.0)}
_DEFAULT_STEPS = {"acceleration": 30, "velocity": 20}
#: The shape model's response may differ from the platform's model by at most this at a design line [dB].
_SHAPE_MISMATCH_DB = 20.0


def _targets(items: tuple[str, ...]) -> dict[str, float]:
    out = {}
    for it in items:
        name, _, val = it.partition("=")
        txt = val.strip()
        try:
            r = float(txt[:-1]) / 100 if txt.endswith("%") else float(txt)
        except ValueError:
            r = math.nan
        if not name.strip() or not (math.isfinite(r) and r > 0):
            raise SpecificationError(f"--target: {it!r} is not NAME=RELATIVE, e.g. wn=0.1% or wn=1e-3")
        out[name.strip()] = r
    return out


def _noise(spec: str | None, platform: Any, experiment: str) -> tuple[Any, str]:
    """The output noise PSD (callable, one-sided) and its description."""
    if spec is None:
        d = platform.noise.accel_noise_density if experiment == "acceleration" else platform.noise.gyro_arw
        unit = "rad/s^2" if experiment == "acceleration" else "rad/s"
        return (lambda f: np.full(np.shape(f), d * d)), f"white, {d:g} {unit}/sqrt(Hz) (the platform's sensor)"
    if Path(spec).is_file():
        psd = read_psd(spec, option="--noise", quantities=(f"{experiment}_noise",))
        return psd.value, f"PSD file {spec} ({psd.range_hz[0]:g}-{psd.range_hz[1]:g} Hz)"
    try:
        d = float(spec)
    except ValueError:
        raise SpecificationError(f"--noise: {spec!r} is neither a PSD file nor a noise density (a number in the "
                                 "output's unit per sqrt(Hz), e.g. 2e-3)") from None
    if not (math.isfinite(d) and d > 0):
        raise SpecificationError(f"--noise: density {spec!r} must be a positive number (output unit per sqrt(Hz))")
    return (lambda f: np.full(np.shape(f), d * d)), f"white, {d:g} per sqrt(Hz)"


def _shape(path: str, platform: Any, experiment: str, freq_hz: np.ndarray, fs: float) -> np.ndarray:
    """Relative line amplitudes ``1/|G|`` from a prior model, refused for another platform."""
    m = load_model(path)
    fit = m.Ga if experiment == "acceleration" else m.Gp
    if fit is None:
        raise SpecificationError(f"--shape {path}: holds no {'Ga' if experiment == 'acceleration' else 'Gp'} fit for "
                                 f"the {experiment} experiment; identify that experiment first")
    w = 2 * np.pi * freq_hz
    ref = platform.Ga_model if experiment == "acceleration" else platform.Gp_model
    G = fit.tf.freqresp(w)
    R = ref.freqresp(w)
    if experiment == "velocity":       # the experiment measures w/v = s Gp~
        G, R = G * 1j * w, R * 1j * w
    mis = np.abs(20 * np.log10(np.abs(G) / np.abs(R)))
    k = int(np.argmax(mis))
    if mis[k] > _SHAPE_MISMATCH_DB:
        raise SpecificationError(f"--shape {path}: the model differs from platform {platform.name}'s by "
                                 f"{mis[k]:.0f} dB at {freq_hz[k]:.4g} Hz, so it is of another platform; identify "
                                 "this platform first, or pass the model's own platform with --platform")
    sfs = fit.quality.get("sampling_hz")
    if sfs and abs(float(sfs) - fs) > 1e-9 * fs:
        raise SpecificationError(f"--shape {path}: the model was fitted to data sampled at {float(sfs):g} Hz, but "
                                 f"--fs is {fs:g} Hz; design at the model's rate or identify at this one")
    return shaped_amplitudes(G)


def _d_optimal(path: str, grid: Any, experiment: str) -> tuple[Any, np.ndarray]:
    """The grid's lines that carry D-optimal power, and their relative amplitudes."""
    if experiment != "acceleration":
        raise SpecificationError("--shape-rule d-optimal: only the acceleration experiment (Ga) is supported")
    # 10 % of the power on 8 log-spaced check lines: the fit needs 8 lines, and the model is checked
    # across the band
    from dualdob.app.plan import d_optimal_weights  # heavy, as in _plan

    w = d_optimal_weights(load_model(path), grid.freq_hz, check_lines=8)
    keep = w > 0
    return replace(grid, bins=grid.bins[keep]), np.sqrt(w[keep] / w[keep].max())


@dataclass(frozen=True)
class ExciteRequest:
    """What ``dualdob excite`` is asked for, as its options give it (texts with units unparsed).

    Attributes
    ----------
    experiment : str
        ``acceleration`` or ``velocity``.
    band, fs_text, period_text, df_text, lines : str or None
        ``--band``, ``--fs``, ``--period``, ``--df``, ``--lines`` (None: the default).
    amplitude : float
        Peak of the signal in the input's unit.
    periods : int
        Multisine periods to play.
    phases : str or None
        Starting phases (None: the kind's default).
    optimise : bool or None
        Minimise the crest factor (None: the kind's default).
    crest_iterations, seed : int
        L-BFGS iterations per L_p stage; seed of the random phases.
    shape_path : str or None
        Prior model shaping the line amplitudes by ``shape_rule``.
    shape_rule : str
        ``snr`` or ``d-optimal``.
    n_steps : int or None
        Stepped sine's steps (None: the experiment's default).
    settle_text, duration_text : str
        Stepped sine's settling time; chirp's length.
    plan_path, noise_spec : str or None
        ``--plan`` model and its ``--noise``.
    target_items : tuple of str
        ``--target NAME=REL`` items.
    """

    experiment: str
    band: str | None
    fs_text: str | None
    period_text: str | None
    df_text: str | None
    lines: str | None
    amplitude: float
    periods: int
    phases: str | None
    optimise: bool | None
    crest_iterations: int
    seed: int
    shape_path: str | None
    shape_rule: str
    n_steps: int | None
    settle_text: str
    duration_text: str
    plan_path: str | None
    noise_spec: str | None
    target_items: tuple[str, ...]


@click.command("excite")
@click.argument("kind", required=False, default="multisine",
                type=click.Choice(["multisine", "odd", "odd-odd", "stepped-sine", "chirp"]))
@click.option("-o", "--output", "prefix", default="excitation", show_default=True,
              help="Path prefix of the files: PREFIX.csv, PREFIX.mat, PREFIX.h, PREFIX.h5.")
@click.option("--formats", default="csv,mat,h,h5", show_default=True,
              help="Which files to write: csv (t, x), mat, h (C header: f32 and int16 arrays), h5 (sweep-file skeleton).")
@platform_option
@json_option
@click.option("--experiment", type=click.Choice(["acceleration", "velocity"]), default="acceleration",
              show_default=True, help="The experiment it excites: acceleration (u [V] -> a) or velocity (v [rad/s] -> w).")
@click.option("--band", default=None, help="Lowest and highest line, e.g. 1-1000Hz (default: the experiment's band).")
@click.option("--fs", "fs_text", default=None, help="Sample rate, e.g. 5kHz (default: the platform's fast rate).")
@click.option("--period", "period_text", default=None, help="Multisine period, e.g. 10s (or --df).")
@click.option("--df", "df_text", default=None, help="Multisine line spacing, e.g. 0.1Hz (or --period).")
@click.option("--lines", "lines", default=None, help="lin (every bin of the band) or log:N (N log-spaced lines); "
                                                     "default log:40 (multisine: near the default stepped sine's 10 steps "
                                                     "per decade), lin (odd, odd-odd).")
@click.option("--amplitude", type=float, default=1.0, show_default=True,
              help="Peak of the signal in the input's unit (V or rad/s): the rig's limit.")
@click.option("--periods", type=int, default=4, show_default=True, help="Multisine: periods to play.")
@click.option("--phases", type=click.Choice(["schroeder", "random"]), default=None,
              help="Starting phases (default schroeder for multisine, random for odd kinds).")
@click.option("--optimise/--no-optimise", "optimise", default=None,
              help="Minimise the crest factor (default on for multisine, off for the odd kinds).")
@click.option("--crest-iterations", type=click.IntRange(min=1), default=40, show_default=True,
              help="L-BFGS iterations per L_p stage of the crest-factor minimisation.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the random phases.")
@click.option("--shape", "shape_path", default=None, type=click.Path(dir_okay=False),
              help="model.json: shape the line amplitudes by this prior model (--shape-rule).")
@click.option("--shape-rule", type=click.Choice(["snr", "d-optimal"]), default="snr", show_default=True,
              help="snr: amplitudes 1/|G|, every output line at the same SNR; d-optimal: 90 % of the power on the "
                   "few lines that maximise the Fisher information of Ga's parameters, 10 % on 8 log-spaced check "
                   "lines (acceleration experiment).")
@click.option("--steps", "n_steps", type=int, default=None, help="Stepped sine: number of log-spaced steps.")
@click.option("--settle", "settle_text", default="0.5s", show_default=True, help="Stepped sine: settling time per step.")
@click.option("--duration", "duration_text", default="20s", show_default=True, help="Chirp: length.")
@click.option("--plan", "plan_path", default=None, type=click.Path(dir_okay=False),
              help="model.json: predict the parameter standard deviations of the fit (and the Cramer-Rao bound) "
                   "for this design: Ga's (acceleration) or Gp's (velocity experiment).")
@click.option("--noise", "noise_spec", default=None,
              help="With --plan: output noise, a density (output unit/sqrt(Hz)) or a dualdob-psd file "
                   "(quantity acceleration_noise or velocity_noise); default the platform's sensor.")
@click.option("--target", "target_items", multiple=True, help="With --plan: NAME=REL, e.g. wn=0.1% (default wn=0.1% for Ga; T1=0.1%, "
                   "or wv=0.1% for a resonant Gp; none for a structure's coefficients).")
def command(kind: str, prefix: str, formats: str, platform_path: str | None, as_json: bool, **options: Any) -> None:
    """Design an excitation: multisine (crest factor minimised), odd or odd-odd random-phase
    multisine (nonlinear-distortion detection), stepped sine or chirp; write it as CSV and MAT (for
    a rig's player), a C header (for firmware) and a sweep-file skeleton that identify reads back
    with the response.

    \b
    Example:
      dualdob excite --band 1-1000Hz --period 10s --lines log:200 --amplitude 1 -o ms
      dualdob excite odd-odd --band 2-400Hz --df 1Hz --periods 8 --amplitude 5 -o oo
      dualdob excite --shape model.json --plan model.json --noise 2e-3 --target wn=0.1%
    """
    req = ExciteRequest(**options)
    fmts = _checked(kind, prefix, formats, req)
    platform = load_platform(platform_path)
    fs = platform.rates.fast_hz if req.fs_text is None else parse_quantity(req.fs_text, "frequency", "--fs")
    lo, hi = _DEFAULT_BAND[req.experiment] if req.band is None else parse_band(req.band, "--band")
    if hi >= fs / 2:
        raise SpecificationError(f"--band: {lo:g}-{hi:g} Hz reaches the Nyquist frequency {fs / 2:g} Hz of --fs "
                                 f"{fs:g} Hz; lower the band's top or raise --fs")
    targets = _targets(req.target_items) if req.target_items else None
    e = _design(kind, req, platform, fs, (lo, hi))
    plan = None if req.plan_path is None else _plan(e, req, platform, targets)
    unit = EXPERIMENTS[req.experiment][1]
    written = _write(e, prefix, fmts, unit, req.experiment, __version__)
    doc = {"excitation": e.to_json(), "unit": unit, "experiment": req.experiment, "files": written,
           "plan": None if plan is None else plan.to_json()}
    if as_json:
        echo_json(doc)
        return
    _print(e, unit, plan, written)


def _checked(kind: str, prefix: str, formats: str, req: ExciteRequest) -> list[str]:
    """The formats to write, after the checks that need no platform (each refusal names its option)."""
    fmts = [f.strip() for f in formats.split(",") if f.strip()]
    bad = [f for f in fmts if f not in _FORMATS]
    if bad or not fmts:
        raise SpecificationError(f"--formats: {', '.join(bad) or 'nothing'} unknown; use a comma list of "
                                 f"{', '.join(_FORMATS)}")
    folder = Path(prefix).parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise SpecificationError(f"-o {prefix}: folder {folder} does not exist or is not writable; choose another path")
    if not (math.isfinite(req.amplitude) and req.amplitude > 0):
        raise SpecificationError(f"--amplitude: {req.amplitude!r} must be a positive peak in the input's unit "
                                 f"({EXPERIMENTS[req.experiment][1]}), e.g. --amplitude 1")
    if kind not in dz.MULTISINE_KINDS:
        for opt, val in (("--period", req.period_text), ("--df", req.df_text), ("--lines", req.lines),
                         ("--shape", req.shape_path), ("--phases", req.phases)):
            if val is not None:
                raise SpecificationError(f"{opt} applies to multisines; a {kind} takes "
                                         f"{'--steps and --settle' if kind == 'stepped-sine' else '--duration'}")
    if req.periods < 1:
        raise SpecificationError(f"--periods: {req.periods} must be at least 1")
    if (req.noise_spec is not None or req.target_items) and req.plan_path is None:
        raise SpecificationError("--noise and --target go with --plan model.json")
    return fmts


def _design(kind: str, req: ExciteRequest, platform: Any, fs: float, band: tuple[float, float]) -> Any:
    """The excitation of ``kind`` over ``band`` [Hz] at ``fs`` [Hz]."""
    lo, hi = band
    if kind in dz.MULTISINE_KINDS:
        family = {"multisine": "full", "odd": "odd", "odd-odd": "odd-odd"}[kind]
        period_s = None if req.period_text is None else parse_quantity(req.period_text, "time", "--period")
        df_hz = None if req.df_text is None else parse_quantity(req.df_text, "frequency", "--df")
        if period_s is None and df_hz is None:
            period_s = math.ceil(fs / lo) / fs          # the shortest whole-sample period holding the lowest line
        rule = req.lines or (DEFAULT_LINES if kind == "multisine" else "lin")
        grid = line_grid((lo, hi), fs, period_s=period_s, df_hz=df_hz, lines=rule, family=family)
        rel = None if req.shape_path is None else _shape(req.shape_path, platform, req.experiment, grid.freq_hz, fs)
        if req.shape_path is not None and req.shape_rule == "d-optimal":
            grid, rel = _d_optimal(req.shape_path, grid, req.experiment)
        return dz.design_multisine(grid, req.amplitude, kind=kind, phases=req.phases, optimise=req.optimise,
                                   relative_amplitudes=rel, periods=req.periods, seed=req.seed,
                                   iterations=req.crest_iterations)
    if kind == "stepped-sine":
        steps = _DEFAULT_STEPS[req.experiment] if req.n_steps is None else req.n_steps
        if steps < 2:
            raise SpecificationError(f"--steps: {steps} must be at least 2")
        return dz.stepped_sine(lo, hi, steps, req.amplitude, fs, settle_s=parse_quantity(req.settle_text, "time", "--settle"))
    return dz.chirp(lo, hi, parse_quantity(req.duration_text, "time", "--duration"), req.amplitude, fs)


def _plan(e: Any, req: ExciteRequest, platform: Any, targets: dict[str, float] | None) -> Any:
    """``--plan``: the fit's predicted parameter sds for ``e`` under the noise of ``--noise``."""
    # the planner is heavy (HEAVY_IMPORTS): an excitation without a plan or a d-optimal shape runs without it
    from dualdob.app.plan import plan_experiment

    psd, noise_txt = _noise(req.noise_spec, platform, req.experiment)
    prior = load_model(req.plan_path)
    if targets is None:
        # "how many periods for 0.1 %" of the mode's frequency (Ga's wn, a resonant Gp's wv) or the lag T1;
        # a structure's coefficients get no default target
        fit = prior.Ga if req.experiment == "acceleration" else prior.Gp
        have = () if fit is None else tuple(fit.params)
        name = next((n for n in ("wn", "wv", "T1") if n in have), None)
        targets = {} if name is None else {name: 1e-3}
    return plan_experiment(e, prior, psd, noise_txt, experiment=req.experiment, targets=targets)


def _write(e: Any, prefix: str, fmts: list[str], unit: str, experiment: str, version: str) -> list[str]:
    out = []
    for f in fmts:
        path = f"{prefix}.{f}"
        if f == "csv":
            writers.write_csv(path, e, unit)
        elif f == "mat":
            writers.write_mat(path, e, unit)
        elif f == "h":
            writers.write_header(path, e, unit, version=version)
        else:
            writers.write_skeleton(path, e, experiment)
        out.append(path)
    return out


def _print(e: Any, unit: str, plan: Any, written: list[str]) -> None:
    rms = float(np.sqrt(np.mean(e.x ** 2)))
    if e.grid is not None:
        g = e.grid
        click.echo(f"{e.kind}: {g.bins.size} lines ({g.family}) in {g.freq_hz[0]:.4g}-{g.freq_hz[-1]:.4g} Hz, "
                   f"df {g.df_hz:.4g} Hz, period {g.period_samples} samples ({g.period_s:.4g} s) at {e.fs_hz:g} Hz, "
                   f"{e.periods} periods ({e.duration_s:.4g} s)")
        click.echo(f"    peak {e.peak:.4g} {unit}, rms {rms:.4g} {unit}, crest factor {e.crest:.3f} "
                   f"(start {e.crest_start:.3f}); {e.method}")
    else:
        n = "" if e.steps is None else f"{e.steps.freq_hz.size} steps, "
        click.echo(f"{e.kind}: {n}{e.duration_s:.4g} s at {e.fs_hz:g} Hz, peak {e.peak:.4g} {unit}, rms {rms:.4g} "
                   f"{unit}; {e.method}")
    if plan is not None:
        click.echo(f"plan ({plan.experiment}: {plan.model}, {plan.n_lines} lines in the model's band, noise {plan.noise}; "
                   f"sd of the fit, whose line variances rest on >= {plan.min_dof} degrees of freedom, and the "
                   "Cramer-Rao bound):")
        for p in plan.params.values():
            extra = ""
            if p.periods_for_target is not None:
                extra = (f"; {100 * p.target_rel:g} % needs {p.periods_for_target} period(s) "
                         f"({p.periods_for_target * plan.period_s:.4g} s)")
            click.echo(f"    {p.name:5s} = {p.value:<10.5g} {p.unit:10s} sd {p.sd:.3g} ({100 * p.rel_sd:.3g} %, bound "
                       f"{p.crb_sd:.3g}) after {plan.periods} period(s){extra}")
        for n in plan.notes:
            click.echo(f"    note: {n}")
    click.echo("wrote " + ", ".join(written))
