r"""The simulated multi-rate loop: assembly of plant, filters and state layout; :func:`simulate`.

Structures (DESIGN.md §2): ``"no_dob"`` (three loops), ``"acc_dob"`` (``Cfa`` only) and
``"dual_dob"`` (``Cfa`` and ``Cfp``). The controllers are the firmware's discrete filters
from :func:`dualdob.discretize.discretize_design` (Tustin, prewarped at the notch of
``Cfa`` and the pole of ``Cfp``; ``Cfp Gp~`` = Tustin(``Cfp``) x ZOH(``Gp~``) with the model
delay in whole frames) unless a :class:`~dualdob.discretize.DiscreteDesign` is passed.
The timing of one fast step is in :mod:`dualdob.sim.kernel` (plain source; the compiled
version that :func:`run_setup` runs is :mod:`dualdob.sim.compiled`).

Sensor noise (seeded, ``numpy.random.default_rng(seed)``, drawn in a fixed order):

* accelerometer: white, one-sided density ``N_a`` [(rad/s^2)/sqrt(Hz)] -> per-sample
  std ``N_a sqrt(fs/2)``; plus a bias random walk ``b_{k+1} = b_k + K_a sqrt(T) n_k``
  (``K_a`` in (rad/s^2)/sqrt(s));
* gyro: angle random walk ``N_w`` [(rad/s)/sqrt(Hz) = rad/sqrt(s)] in the IEEE-952 sense
  (two-sided rate PSD ``N_w^2``) -> per-sample std ``N_w sqrt(fs)``; plus a bias random walk;
* CCD: white centroid noise, ``ccd_noise_rms`` [rad] per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from dualdob.discretize import DiscreteDesign, DiscreteFilter, discretize, discretize_design
from dualdob.errors import SpecificationError
from dualdob.platform import Design, Platform

from .disturbance import as_disturbance
from .kernel import MODE_CLOSED, MODE_OPEN, MODE_VELOCITY, N_OUT
from .plant import SampledPlant, sampled_plant

__all__ = ["STRUCTURES", "LoopSetup", "SimResult", "build_loop", "simulate", "noise_sequences", "run_setup", "zero_filter"]

STRUCTURES = ("no_dob", "acc_dob", "dual_dob")
_MODES = {"closed": MODE_CLOSED, "velocity": MODE_VELOCITY, "open": MODE_OPEN}
_ZERO_SOS = np.array([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class LoopSetup:
    """Everything the kernel needs, plus the layout of the flat state vector.

    State vector ``xs``: ``[0:n]`` plant; ``[foff[j]: foff[j] + 2 m_j]`` the DF2T states of
    filter ``j`` (Ca, Cv, Cfa, CfaGa, Cp, Cfp, CfpGp; ``m_j`` sections); ``[off_ccd: +L]``
    the CCD shift register (newest first); ``[off_cg: +md]`` the model-delay register of
    ``Cfp Gp~``; ``[off_misc]`` the held velocity command ``v``, ``[off_misc + 1]`` the held
    command ``u``, ``[off_misc + 2]`` the held CCD reading.
    """

    plant: SampledPlant
    discrete: DiscreteDesign
    structure: str
    mode: int
    sos: np.ndarray
    fsec: np.ndarray
    foff: np.ndarray
    iparams: np.ndarray
    fparams: np.ndarray
    n_state: int
    ratio: int
    fast_hz: float

    def initial_state(self) -> np.ndarray:
        """All-zero state vector."""
        return np.zeros(self.n_state)


def zero_filter(name: str, fs: float) -> DiscreteFilter:
    """A filter whose output is 0 at ``fs`` [Hz]: an observer switched off (its fallback mode)."""
    return DiscreteFilter(name=name, sos=_ZERO_SOS.copy(), fs_hz=fs, method="zero")


def discrete_for(platform: Platform, design: Design | None, discrete: DiscreteDesign | None) -> DiscreteDesign:
    """The discrete filters of ``design`` (zero observers when ``design`` is ``None``)."""
    if discrete is not None:
        return discrete
    if design is not None:
        return discretize_design(platform, design)
    fast, ccd = platform.rates.fast_hz, platform.rates.ccd_hz
    return DiscreteDesign(
        Ca=discretize(platform.Ca, fast, name="Ca"), Cv=discretize(platform.Cv, fast, name="Cv"),
        Cfa=zero_filter("Cfa", fast), CfaGa=zero_filter("CfaGa", fast),
        Cp=discretize(platform.Cp, ccd, name="Cp"), Cfp=zero_filter("Cfp", ccd),
        CfpGp=DiscreteFilter(name="CfpGp", sos=_ZERO_SOS.copy(), fs_hz=ccd, method="zero",
                             delay_samples=platform.model_delay_frames),
    )


def build_loop(platform: Platform, design: Design | None, *, structure: str = "dual_dob",
               discrete: DiscreteDesign | None = None, mode: str = "closed",
               saturation: bool = False, quantization: bool = False,
               adc_full_scale: tuple[float, float, float] = (200.0, 5.0, 0.05)) -> LoopSetup:
    """Assemble the loop of ``platform`` with ``design`` in ``structure``.

    Parameters
    ----------
    platform : Platform
    design : Design or None
        Observer compensators; ``None`` only with ``structure="no_dob"``.
    structure : {"no_dob", "acc_dob", "dual_dob"}
    discrete : DiscreteDesign, optional
        Discrete filters to run (e.g. quantised firmware coefficients); default
        :func:`dualdob.discretize.discretize_design`.
    mode : {"closed", "velocity", "open"}
        All loops closed; velocity command from outside (position loop open); command
        ``u`` from outside (all loops open).
    saturation : bool
        Clip ``|u| <= platform.actuator.saturation_v``.
    quantization : bool
        DAC (``dac_bits`` over +-saturation_v) and ADC (``adc_bits`` over
        +-``adc_full_scale`` = (accelerometer [rad/s^2], gyro [rad/s], CCD [rad])) rounding.
    """
    if structure not in STRUCTURES:
        raise SpecificationError(f"structure {structure!r} is unknown; use one of {', '.join(STRUCTURES)}")
    if mode not in _MODES:
        raise SpecificationError(f"mode {mode!r} is unknown; use closed, velocity or open")
    if design is None and discrete is None and structure != "no_dob":
        raise SpecificationError(f"structure {structure} needs a design (Cfa, Cfp); pass one or use no_dob")
    rates = platform.rates
    dd = discrete_for(platform, design, discrete)
    filters = [dd.Ca, dd.Cv, dd.Cfa, dd.CfaGa, dd.Cp, dd.Cfp, dd.CfpGp]
    for f, fs in zip(filters, [rates.fast_hz] * 4 + [rates.ccd_hz] * 3):
        if abs(f.fs_hz - fs) > 1e-9 * fs:
            raise SpecificationError(f"discrete filter {f.name} runs at {f.fs_hz:g} Hz but its loop runs at {fs:g} Hz")
    for f in filters[:6]:
        if f.delay_samples:
            raise SpecificationError(f"discrete filter {f.name} carries a delay of {f.delay_samples} samples; only CfpGp may")
    plant = sampled_plant(platform.Ga, rates.fast_hz, platform.Ga_delay_s)
    n = plant.Ad.shape[0]
    sos = np.ascontiguousarray(np.vstack([np.asarray(f.sos, float) for f in filters]))
    if np.any(np.abs(sos[:, 3] - 1.0) > 1e-12):
        sos = sos / sos[:, 3:4]
    counts = [len(f.sos) for f in filters]
    fsec = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    foff = (n + 2 * fsec[:-1]).astype(np.int64)
    L = int(rates.ccd_latency_frames)
    md = int(dd.CfpGp.delay_samples)
    off_ccd = n + 2 * int(fsec[-1])
    off_cg = off_ccd + L
    off_misc = off_cg + md
    n_state = off_misc + 3
    use_cfa = int(structure in ("acc_dob", "dual_dob"))
    use_cfp = int(structure == "dual_dob")
    iparams = np.array([n, rates.ratio, L, md, _MODES[mode], use_cfa, use_cfp, off_ccd, off_cg, off_misc], dtype=np.int64)
    act = platform.actuator
    usat = act.saturation_v if saturation else math.inf
    dac = 2 * act.saturation_v / 2**act.dac_bits if (quantization and act.dac_bits and math.isfinite(act.saturation_v)) else 0.0
    adc = [2 * fsr / 2**act.adc_bits if (quantization and act.adc_bits) else 0.0 for fsr in adc_full_scale]
    fparams = np.array([plant.cab, usat, dac, *adc], dtype=float)
    return LoopSetup(plant=plant, discrete=dd, structure=structure, mode=_MODES[mode], sos=sos, fsec=fsec,
                     foff=foff, iparams=iparams, fparams=fparams, n_state=n_state, ratio=rates.ratio,
                     fast_hz=rates.fast_hz)


@dataclass(frozen=True)
class SimResult:
    """A simulation run, sampled at the fast rate.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Times of the fast samples [s].
    th : ndarray
        Line-of-sight error ``th_p + th_d`` at ``t`` [rad].
    th_d : ndarray
        Base disturbance angle [rad].
    u : ndarray
        Actuator command [V] applied (held) from ``t``.
    a_m, w_m : ndarray
        Accelerometer [rad/s^2] and gyro [rad/s] readings.
    v : ndarray
        Velocity command [rad/s] in force at ``t``.
    t_ccd, th_m : ndarray
        CCD frame times [s] and the readings delivered then [rad] (taken ``latency``
        frames earlier).
    structure : str
    seed : int
    fast_hz, ccd_hz : float
    """

    t: np.ndarray
    th: np.ndarray
    th_d: np.ndarray
    u: np.ndarray
    a_m: np.ndarray
    w_m: np.ndarray
    v: np.ndarray
    t_ccd: np.ndarray
    th_m: np.ndarray
    structure: str
    seed: int
    fast_hz: float
    ccd_hz: float


def noise_sequences(platform: Platform, n_fast: int, seed: "int | np.random.SeedSequence", *, enabled: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerometer [rad/s^2] and gyro [rad/s] noise per fast step, CCD noise [rad] per frame.

    Drawn from ``numpy.random.default_rng(seed)`` in a fixed order (accelerometer white,
    accelerometer bias, gyro white, gyro bias, CCD); models in the module docstring.
    """
    R = platform.rates.ratio
    n_frames = n_fast // R + 1
    if not enabled:
        return np.zeros(n_fast), np.zeros(n_fast), np.zeros(n_frames)
    nz = platform.noise
    fs = platform.rates.fast_hz
    T = 1.0 / fs
    rng = np.random.default_rng(seed)
    na = nz.accel_noise_density * math.sqrt(platform.rates.nyquist_hz) * rng.standard_normal(n_fast)
    na += np.concatenate([[0.0], np.cumsum(nz.accel_bias_instability * math.sqrt(T) * rng.standard_normal(n_fast - 1))])
    nw = nz.gyro_arw * math.sqrt(fs) * rng.standard_normal(n_fast)
    nw += np.concatenate([[0.0], np.cumsum(nz.gyro_bias_instability * math.sqrt(T) * rng.standard_normal(n_fast - 1))])
    nth = nz.ccd_noise_rms * rng.standard_normal(n_frames)
    return na, nw, nth


def run_setup(setup: LoopSetup, *, thd: np.ndarray, wd: np.ndarray, ad: np.ndarray, na: np.ndarray,
              nw: np.ndarray, nth: np.ndarray, u_ext: np.ndarray | None = None, v_ext: np.ndarray | None = None,
              xs: np.ndarray | None = None, progress: Callable[[int], Any] | None = None,
              chunk: int = 50_000) -> np.ndarray:
    """Run the kernel over all samples (in chunks, calling ``progress(n_done_samples)``).

    Returns the ``(N, 6)`` output array (th, u, a_m, w_m, v, th_m). Runs the numba-compiled
    kernel (:mod:`dualdob.sim.compiled`, imported here, not at module import).
    """
    from .compiled import run_loop

    N = thd.size
    R = setup.ratio
    chunk = max(R, (chunk // R) * R)
    z = np.zeros(N)
    u_ext = z if u_ext is None else np.ascontiguousarray(u_ext, float)
    v_ext = z if v_ext is None else np.ascontiguousarray(v_ext, float)
    xs = setup.initial_state() if xs is None else xs
    out = np.empty((N, N_OUT))
    p = setup.plant
    for k0 in range(0, N, chunk):
        k1 = min(N, k0 + chunk)
        f0 = k0 // R
        run_loop(p.Ad, p.Bd, p.cvec, setup.iparams, setup.fparams, setup.sos, setup.fsec, setup.foff, xs, k0,
                 thd[k0:k1], wd[k0:k1], ad[k0:k1], na[k0:k1], nw[k0:k1], nth[f0:], u_ext[k0:k1], v_ext[k0:k1],
                 out[k0:k1])
        if progress is not None:
            progress(k1 - k0)
    return out


def simulate(platform: Platform, design: Design | None, *, structure: str, duration_s: float,
             disturbance: Any = None, noise: bool = True, seed: int = 0,
             discrete: DiscreteDesign | None = None, saturation: bool = False, quantization: bool = False,
             progress: Callable[[int], Any] | None = None) -> SimResult:
    """Simulate the closed multi-rate loop under a base disturbance.

    Parameters
    ----------
    platform : Platform
    design : Design or None
        Observer compensators (``None``: three loops only, ``structure="no_dob"``).
    structure : {"no_dob", "acc_dob", "dual_dob"}
    duration_s : float
        Simulated time [s], > 0.
    disturbance : SineDisturbance, list of them, or None
        Base motion ``th_d`` [rad]; it enters as an inertial output disturbance
        (CCD sees ``th_p + th_d``, the gyro ``w_p + th_d'``, the accelerometer
        ``a_p + th_d''``, derivatives analytic).
    noise : bool
        Sensor noise of ``platform.noise`` on or off.
    seed : int
        Seed of the noise.
    discrete : DiscreteDesign, optional
        Filters to run instead of :func:`dualdob.discretize.discretize_design`.
    saturation, quantization : bool
        Actuator limits of ``platform.actuator`` (:func:`build_loop`).
    progress : callable, optional
        Called with the number of fast samples done after each chunk.

    Returns
    -------
    SimResult

    Raises
    ------
    SpecificationError
        Non-positive duration, unknown structure, missing design.
    """
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
        raise SpecificationError(f"duration must be a positive number of seconds, got {duration_s!r}")
    setup = build_loop(platform, design, structure=structure, discrete=discrete,
                       saturation=saturation, quantization=quantization)
    fs = platform.rates.fast_hz
    R = platform.rates.ratio
    N = max(R, int(round(duration_s * fs)))
    t = np.arange(N) / fs
    dist = as_disturbance(disturbance)
    if dist is None:
        thd = wd = ad = np.zeros(N)
    else:
        thd, wd, ad = dist.signals(t)
    na, nw, nth = noise_sequences(platform, N, seed, enabled=noise)
    out = run_setup(setup, thd=thd, wd=wd, ad=ad, na=na, nw=nw, nth=nth, progress=progress)
    frames = np.arange(0, N, R)
    return SimResult(t=t, th=out[:, 0].copy(), th_d=thd, u=out[:, 1].copy(), a_m=out[:, 2].copy(),
                     w_m=out[:, 3].copy(), v=out[:, 4].copy(), t_ccd=t[frames], th_m=out[frames, 5].copy(),
                     structure=structure, seed=int(seed), fast_hz=fs, ccd_hz=platform.rates.ccd_hz)
