r"""The paper's two identification experiments on the simulated platform -> ``SweepFile``.

* **Acceleration object** ``Ga``: command ``u`` [V] -> accelerometer ``a_m`` [rad/s^2],
  1-1000 Hz, **open loop** (``Ga`` is stable and has two zeros at ``s = 0``, so the mirror
  angle stays bounded without any loop). ``u`` is the DAC output, held (zero-order hold)
  over each 5 kHz period; the accelerometer is sampled at the start of each period.
  The sampled response is therefore the ZOH equivalent of ``Ga``,
  ``Ga(jw) exp(-jw T/2) sinc(f T) + aliases`` with ``T = 1/fast_hz``: at 500 Hz the hold
  adds -18 deg and -0.14 dB. ``/truth`` attribute ``hold_delay_s`` = ``T/2`` says so; an
  identifier should fit ``Ga exp(-s T/2)`` or divide the hold out.
* **Velocity object** ``Gv = w/v``: velocity command ``v`` [rad/s] -> gyro ``w_m``
  [rad/s], 1-100 Hz, with the acceleration and velocity loops closed (three-loop inner
  loops, no observer) and the position loop open. The true object is
  ``Gv = (Ga Ca Cv / s) / (1 + Ga Ca + Ga Ca Cv / s)`` (continuous; the fast hold, i.e.
  ``Ga -> Ga exp(-s T/2)``, is **not** in ``Gv_num``/``Gv_den``); ``Gp~ = Gv / s``.

Excitations: ``stepped-sine`` (log-spaced steps, each settled then analysed over whole
periods; windows in ``step_start``/``step_stop``), ``chirp`` (logarithmic sweep) and
``multisine`` (Schroeder-phased lines on a grid of ``1/period``, periodic, repeated).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from dualdob.errors import SpecificationError
from dualdob.excite import design as excite_design
from dualdob.excite.crest import schroeder_phases, synthesize
from dualdob.platform import Platform
from dualdob.sweepfile import Experiment, SweepFile
from dualdob.synthetic import plant_truth
from dualdob.velocity import velocity_object

from .loop import build_loop, noise_sequences, run_setup

_log = logging.getLogger(__name__)

__all__ = ["SWEEP_EXCITATIONS", "ExcitationSignal", "default_sweep_ranges_hz", "stepped_sine", "chirp", "multisine", "sweep_experiments",
           "play_sweep"]

SWEEP_EXCITATIONS = ("stepped-sine", "chirp", "multisine")


@dataclass(frozen=True)
class ExcitationSignal:
    """An excitation sampled at ``fs_hz``; stepped-sine windows when applicable."""

    x: np.ndarray
    fs_hz: float
    kind: str
    step_freq: np.ndarray | None = None
    step_start: np.ndarray | None = None
    step_stop: np.ndarray | None = None


def default_sweep_ranges_hz(platform: Platform) -> tuple[tuple[float, float], tuple[float, float]]:
    """The default sweep ranges [Hz] of the acceleration and the velocity experiment.

    From 1 Hz to 0.4 of the fast Nyquist frequency (acceleration) and to a tenth of that
    (velocity): the paper's 1-1000 Hz and 1-100 Hz at 5 kHz, and ranges that follow the rate
    of any other platform, so that the acceleration sweep stays clear of the Nyquist frequency,
    where the hold and the aliases dominate the sampled response.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> default_sweep_ranges_hz(load_platform())
    ((1.0, 1000.0), (1.0, 100.0))
    """
    top = 0.4 * platform.rates.nyquist_hz
    return (1.0, top), (1.0, top / 10)


def _check_range(rng: tuple[float, float], nyquist_hz: float, what: str) -> None:
    f0, f1 = rng
    if not (np.isfinite(f0) and np.isfinite(f1) and 0 < f0 < f1):
        raise SpecificationError(f"{what} range {f0:g}-{f1:g} Hz: need 0 < low < high")
    if f1 >= nyquist_hz:
        raise SpecificationError(f"{what} range {f0:g}-{f1:g} Hz reaches the sampling Nyquist frequency "
                                 f"{nyquist_hz:g} Hz; lower the upper limit")


def _signal(e: Any) -> ExcitationSignal:
    st = e.steps
    return ExcitationSignal(e.signal, e.fs_hz, e.kind, None if st is None else st.freq_hz,
                            None if st is None else st.start, None if st is None else st.stop)


def stepped_sine(f0: float, f1: float, n_steps: int, amplitude: float, fs: float, *,
                 settle_periods: float = 1.0, settle_s: float = 0.25, measure_periods: int = 4,
                 measure_s: float = 0.4) -> ExcitationSignal:
    """Log-spaced stepped sine (:func:`dualdob.excite.design.stepped_sine`)."""
    return _signal(excite_design.stepped_sine(f0, f1, n_steps, amplitude, fs, settle_periods=settle_periods, settle_s=settle_s,
                                               measure_periods=measure_periods, measure_s=measure_s))


def chirp(f0: float, f1: float, duration_s: float, amplitude: float, fs: float) -> ExcitationSignal:
    """Logarithmic chirp from ``f0`` to ``f1`` [Hz] over ``duration_s`` [s] (:func:`dualdob.excite.design.chirp`)."""
    return _signal(excite_design.chirp(f0, f1, duration_s, amplitude, fs))


def multisine(f0: float, f1: float, period_s: float, n_periods: int, amplitude: float, fs: float,
              *, n_lines: int = 60) -> ExcitationSignal:
    """Schroeder-phased multisine, lines log-spaced on the ``1/period_s`` grid in ``[f0, f1]``,
    scaled so its peak is ``amplitude``, repeated ``n_periods`` times (periodic)."""
    df = 1.0 / period_s
    k = np.unique(np.clip(np.round(np.geomspace(f0, f1, n_lines) / df), max(1, math.ceil(f0 / df)), math.floor(f1 / df)))
    N = int(round(period_s * fs))
    # sin(w t + ph) = cos(w t + ph - pi/2)
    x = synthesize(N, k.astype(np.int64), np.ones(k.size), schroeder_phases(np.ones(k.size)) - np.pi / 2)
    x *= amplitude / np.max(np.abs(x))
    return ExcitationSignal(np.tile(x, n_periods), fs, "multisine")


def sweep_experiments(platform: Platform, *, excitation: str = "stepped-sine", seed: int = 0, noise: bool = True,
                      accel_range_hz: tuple[float, float] | None = None,
                      velocity_range_hz: tuple[float, float] | None = None,
                      accel_amplitude_v: float = 1.0, velocity_amplitude: float = 0.02,
                      accel_steps: int = 30, velocity_steps: int = 20, duration_s: float = 20.0,
                      progress: Callable[[int, int], Any] | None = None) -> SweepFile:
    """Simulate the acceleration and velocity experiments (module docstring) into a SweepFile.

    Parameters
    ----------
    platform : Platform
    excitation : {"stepped-sine", "chirp", "multisine"}
    seed : int
        Seed of the sensor noise (acceleration experiment ``seed``, velocity ``seed + 1``
        drawn from one ``SeedSequence``); same seed, identical datasets.
    noise : bool
        Sensor noise on or off.
    accel_range_hz, velocity_range_hz : (float, float), optional
        Sweep ranges [Hz]; must stay below ``rates.nyquist_hz`` (default: :func:`default_sweep_ranges_hz`).
    accel_amplitude_v : float
        Amplitude of ``u`` [V].
    velocity_amplitude : float
        Amplitude of ``v`` [rad/s].
    accel_steps, velocity_steps : int
        Stepped sine: number of log-spaced steps.
    duration_s : float
        Chirp: duration of each experiment; multisine: about this long (whole periods) [s].
    progress : callable, optional
        ``progress(done_samples, total_samples)`` after each simulated chunk.

    Returns
    -------
    SweepFile
        Experiments ``acceleration`` and ``velocity``; ``truth`` as in ``docs/simulator.md``.

    Raises
    ------
    SpecificationError
        Unknown excitation, range at or above Nyquist, non-positive amplitude or duration.
    """
    if excitation not in SWEEP_EXCITATIONS:
        raise SpecificationError(f"excitation {excitation!r} is unknown; use one of {', '.join(SWEEP_EXCITATIONS)}")
    fs = platform.rates.fast_hz
    dflt_a, dflt_v = default_sweep_ranges_hz(platform)
    accel_range_hz = dflt_a if accel_range_hz is None else accel_range_hz
    velocity_range_hz = dflt_v if velocity_range_hz is None else velocity_range_hz
    _check_range(accel_range_hz, platform.rates.nyquist_hz, "acceleration sweep")
    _check_range(velocity_range_hz, platform.rates.nyquist_hz, "velocity sweep")
    for name, val in (("acceleration amplitude", accel_amplitude_v), ("velocity amplitude", velocity_amplitude),
                      ("duration", duration_s)):
        if not (np.isfinite(val) and val > 0):
            raise SpecificationError(f"{name} must be positive, got {val!r}")
    for name, val in (("accel_steps", accel_steps), ("velocity_steps", velocity_steps)):
        if int(val) < 2:
            raise SpecificationError(f"{name} must be at least 2, got {val!r}")

    def make(rng: tuple[float, float], amp: float, steps: int, settle_s: float) -> ExcitationSignal:
        if excitation == "stepped-sine":
            return stepped_sine(rng[0], rng[1], steps, amp, fs, settle_s=settle_s)
        if excitation == "chirp":
            return chirp(rng[0], rng[1], duration_s, amp, fs)
        period = max(2.0, 1.0 / rng[0])
        return multisine(rng[0], rng[1], period, max(2, int(round(duration_s / period))), amp, fs)

    ex_a = make(accel_range_hz, accel_amplitude_v, accel_steps, 0.5)
    ex_v = make(velocity_range_hz, velocity_amplitude, velocity_steps, 0.5)
    total = ex_a.x.size + ex_v.x.size
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    seeds = np.random.SeedSequence(int(seed)).generate_state(2)
    exps = {}
    for name, ex, mode, s in (("acceleration", ex_a, "open", seeds[0]), ("velocity", ex_v, "velocity", seeds[1])):
        setup = build_loop(platform, None, structure="no_dob", mode=mode)
        N = ex.x.size
        na, nw, nth = noise_sequences(platform, N, int(s), enabled=noise)
        z = np.zeros(N)
        out = run_setup(setup, thd=z, wd=z, ad=z, na=na, nw=nw, nth=nth,
                        u_ext=ex.x if mode == "open" else None, v_ext=ex.x if mode == "velocity" else None,
                        progress=tick)
        y = out[:, 2] if name == "acceleration" else out[:, 3]
        exps[name] = Experiment(name=name, fs_hz=fs, excitation=excitation, input=ex.x.copy(), output=y.copy(),
                                input_units="V" if name == "acceleration" else "rad/s",
                                output_units="rad/s^2" if name == "acceleration" else "rad/s",
                                step_freq=ex.step_freq, step_start=ex.step_start, step_stop=ex.step_stop)
    _log.info("sweep (%s, seed %d): %s", excitation, seed,
              ", ".join(f"{k} {e.input.size / e.fs_hz:.1f} s" for k, e in exps.items()))
    return SweepFile(experiments=exps, truth=_truth(platform, seed, noise, excitation, accel_amplitude_v,
                                                    velocity_amplitude, accel_range_hz, velocity_range_hz))


def play_sweep(platform: Platform, skeleton: SweepFile, *, seed: int = 0, noise: bool = True,
               saturation: bool = False, progress: Callable[[int, int], Any] | None = None) -> SweepFile:
    """Play the designed inputs of a sweep-file skeleton (``dualdob excite``) on the simulated
    platform: each experiment as in :func:`sweep_experiments` (acceleration open loop, velocity
    with the inner loops closed), its ``output`` filled in, the design's period, lines and step
    windows kept.

    Parameters
    ----------
    platform : Platform
    skeleton : SweepFile
        Experiments with ``input`` (and no ``output``) at the platform's fast rate.
    seed, noise :
        As :func:`sweep_experiments` (experiment ``i`` gets the ``i``-th seed of one ``SeedSequence``).
    saturation : bool
        Clip the actuator command at ``platform.actuator.saturation_v`` (the recorded input stays
        the designed command): a rig whose amplifier saturates.
    progress : callable, optional

    Raises
    ------
    SpecificationError
        An experiment without an input, or at a rate other than the platform's fast rate.
    """
    fs = platform.rates.fast_hz
    exps = {}
    total = sum(e.input.size for e in skeleton.experiments.values() if e.input is not None)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    seeds = np.random.SeedSequence(int(seed)).generate_state(max(2, len(skeleton.experiments)))
    for i, (name, e) in enumerate(skeleton.experiments.items()):
        if e.input is None:
            raise SpecificationError(f"{skeleton.source}: /{name} holds no input to play; write one with dualdob excite")
        if e.fs_hz is None or abs(e.fs_hz - fs) > 1e-9 * fs:
            raise SpecificationError.on(None, f"{skeleton.source}: /{name} is sampled at {e.fs_hz} Hz but the platform's "
                                        f"fast loop runs at {fs:g} Hz; design the excitation with {{excite.fs_hz}} {fs:g}")
        mode = "open" if name == "acceleration" else "velocity"
        setup = build_loop(platform, None, structure="no_dob", mode=mode, saturation=saturation)
        N = e.input.size
        na, nw, nth = noise_sequences(platform, N, int(seeds[i]), enabled=noise)
        z = np.zeros(N)
        out = run_setup(setup, thd=z, wd=z, ad=z, na=na, nw=nw, nth=nth,
                        u_ext=e.input if mode == "open" else None, v_ext=e.input if mode == "velocity" else None,
                        progress=tick)
        y = out[:, 2] if name == "acceleration" else out[:, 3]
        exps[name] = replace(e, output=y.copy())
    first = next(iter(exps.values()))
    amp = {n: float(np.max(np.abs(e.input))) for n, e in exps.items()}
    rng = {n: (float(e.excited_bins[0] * e.fs_hz / e.period_samples), float(e.excited_bins[-1] * e.fs_hz / e.period_samples))
           if e.excited_bins is not None else (math.nan, math.nan) for n, e in exps.items()}
    truth = _truth(platform, seed, noise, first.excitation, amp.get("acceleration", 0.0), amp.get("velocity", 0.0),
                   rng.get("acceleration", (math.nan, math.nan)), rng.get("velocity", (math.nan, math.nan)))
    truth["excitation_file"] = skeleton.source
    truth["saturation_v"] = float(platform.actuator.saturation_v) if saturation else math.inf
    return SweepFile(experiments=exps, truth=truth)


def _truth(platform: Platform, seed: int, noise: bool, excitation: str, amp_a: float, amp_v: float,
           ra: tuple[float, float], rv: tuple[float, float]) -> dict[str, Any]:
    nz = platform.noise
    t: dict[str, Any] = {
        "seed": int(seed),
        "noise": int(bool(noise)),
        "excitation": excitation,
        **plant_truth(platform.Ga, velocity_object(platform.Ga, platform.Ca, platform.Cv)),
        "Gv_includes_hold": 0,
        "hold_delay_s": float(platform.hold_delay_s),
        "fast_hz": float(platform.rates.fast_hz),
        "acceleration_loop": "open loop: u from the excitation, no controller running",
        "velocity_loop": "acceleration and velocity loops closed (Ca, Cv; no observer), position loop open",
        "accel_amplitude_V": float(amp_a), "velocity_amplitude_rad_s": float(amp_v),
        "accel_range_hz": np.asarray(ra, float), "velocity_range_hz": np.asarray(rv, float),
        "accel_noise_density": float(nz.accel_noise_density) if noise else 0.0,
        "accel_bias_random_walk": float(nz.accel_bias_instability) if noise else 0.0,
        "gyro_arw": float(nz.gyro_arw) if noise else 0.0,
        "gyro_bias_random_walk": float(nz.gyro_bias_instability) if noise else 0.0,
        "ccd_noise_rms": float(nz.ccd_noise_rms) if noise else 0.0,
        "accel_noise_std_per_sample": float(nz.accel_noise_density * math.sqrt(platform.rates.nyquist_hz)) if noise else 0.0,
        "gyro_noise_std_per_sample": float(nz.gyro_arw * math.sqrt(platform.rates.fast_hz)) if noise else 0.0,
    }
    return t
