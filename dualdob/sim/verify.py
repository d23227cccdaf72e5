r"""Time-domain disturbance test of a design (the paper's Sec. 5, Table 1).

For each frequency a sinusoidal base disturbance ``th_d = A sin(2 pi f t)`` [rad] is applied
to the closed loop in each structure (NO-DOB, ACC-DOB, Dual-DOB), with the same sensor-noise
realisation (same seed) in all three. The line-of-sight error ``th = th_p + th_d`` is
analysed after the transient: over the last whole periods of the disturbance inside
``[transient_s, duration_s)``, its RMS and peak (max |th|) [rad].

Before simulating, the exact multi-rate stability of each structure is checked
(:func:`dualdob.sim.stability.require_stable`); an unstable design is refused with
:class:`~dualdob.errors.UnstableDesignError`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from dualdob.discretize import DiscreteDesign
from dualdob.errors import SpecificationError
from dualdob.platform import Design, Platform

from .disturbance import SineDisturbance
from .loop import STRUCTURES, build_loop, noise_sequences, run_setup
from .stability import require_stable

_log = logging.getLogger(__name__)

__all__ = ["VerifyRow", "VerifyResult", "verify", "analysis_window"]


@dataclass(frozen=True)
class VerifyRow:
    """One disturbance frequency.

    Attributes
    ----------
    freq_hz : float
    rms, peak : dict of str to float
        Per structure (``no_dob``, ``acc_dob``, ``dual_dob``), line-of-sight error [rad].
    """

    freq_hz: float
    rms: dict[str, float]
    peak: dict[str, float]


@dataclass(frozen=True)
class VerifyResult:
    """Result of :func:`verify`.

    Attributes
    ----------
    rows : list of VerifyRow
    settings : dict
        Amplitude [rad], duration and transient [s], seed, noise, discrete format, platform
        and design names, stability verdicts.
    traces : dict of float to dict of str to (t, th)
        Error traces of the analysis window (for the plot); not serialised.
    """

    rows: list[VerifyRow]
    settings: dict[str, Any]
    traces: dict[float, dict[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict, repr=False)

    def to_json(self) -> dict[str, Any]:
        """``{"rows": [{"freq_hz", "rms": {...}, "peak": {...}}, ...], "settings": {...}, "units": "rad"}``."""
        return {
            "rows": [{"freq_hz": r.freq_hz, "rms": dict(r.rms), "peak": dict(r.peak)} for r in self.rows],
            "settings": dict(self.settings),
            "units": "rad",
        }


def analysis_window(t: np.ndarray, freq_hz: float, transient_s: float) -> slice:
    """Samples of the last whole disturbance periods at or after ``transient_s`` [s]."""
    fs = 1.0 / (t[1] - t[0])
    n_total = t.size
    k0 = int(math.ceil(transient_s * fs))
    periods = math.floor((n_total - k0) * freq_hz / fs)
    if periods < 1:
        return slice(k0, n_total)
    n = int(round(periods * fs / freq_hz))
    return slice(n_total - n, n_total)


def verify(platform: Platform, design: Design, freqs_hz: Sequence[float], *, amplitude: float = 1e-3,
           duration_s: float = 20.0, seed: int = 0, noise: bool = True, discrete: DiscreteDesign | None = None,
           transient_s: float | None = None, keep_traces: bool = False, saturation: bool = False,
           quantization: bool = False,
           progress: Callable[[int], Any] | None = None) -> VerifyResult:
    """Residual line-of-sight error of NO-DOB, ACC-DOB and Dual-DOB under sinusoidal base motion.

    Parameters
    ----------
    platform : Platform
    design : Design
    freqs_hz : sequence of float
        Disturbance frequencies [Hz], each in ``(0, rates.nyquist_hz)``.
    amplitude : float
        Disturbance amplitude [rad], > 0.
    duration_s : float
        Simulated time per run [s], > 0.
    seed : int
        Noise seed (the same realisation for the three structures at one frequency).
    noise : bool
    discrete : DiscreteDesign, optional
        Discrete filters (e.g. quantised firmware coefficients).
    transient_s : float, optional
        Start of the analysis [s]; default half the duration.
    keep_traces : bool
        Keep the analysed error traces (for plotting).
    saturation, quantization : bool
        Actuator saturation and DAC/ADC quantisation of ``platform.actuator``
        (:func:`dualdob.sim.loop.build_loop`); off by default (the linear loop).
    progress : callable, optional
        Called with the number of fast samples done.

    Returns
    -------
    VerifyResult

    Raises
    ------
    SpecificationError
        Non-positive amplitude or duration, frequency outside ``(0, rates.nyquist_hz)``.
    UnstableDesignError
        The multi-rate loop is unstable with ACC-DOB or Dual-DOB.
    """
    freqs = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    if not (np.isfinite(amplitude) and amplitude > 0):
        raise SpecificationError.on(None, f"{{amplitude}} must be a positive angle in rad, got {amplitude!r}")
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise SpecificationError.on(None, f"{{duration_s}} must be a positive number of seconds, got {duration_s!r}")
    fs, nyq = platform.rates.fast_hz, platform.rates.nyquist_hz
    if freqs.size == 0 or np.any(~np.isfinite(freqs)) or np.any(freqs <= 0) or np.any(freqs >= nyq):
        raise SpecificationError.on("freqs_hz", f"frequencies must lie in (0, {nyq:g}) Hz, got {freqs.tolist()}")
    tr = duration_s / 2 if transient_s is None else float(transient_s)
    if not 0 <= tr < duration_s:
        raise SpecificationError(f"transient {tr:g} s must lie in [0, duration {duration_s:g} s)")
    verdicts = require_stable(platform, design, discrete=discrete)
    setups = {st: build_loop(platform, None if st == "no_dob" else design, structure=st,
                             discrete=None if st == "no_dob" else discrete, saturation=saturation,
                             quantization=quantization) for st in STRUCTURES}
    R = platform.rates.ratio
    N = max(R, int(round(duration_s * fs)))
    t = np.arange(N) / fs
    rows: list[VerifyRow] = []
    traces: dict[float, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    # one independent noise stream per frequency, spawned from the seed (seed + i would let
    # seed 0's second frequency reuse seed 1's first)
    streams = np.random.SeedSequence(int(seed)).spawn(len(freqs))
    for i, f in enumerate(freqs):
        thd, wd, ad = SineDisturbance(amplitude, float(f)).signals(t)
        na, nw, nth = noise_sequences(platform, N, streams[i], enabled=noise)
        win = analysis_window(t, float(f), tr)
        rms, peak = {}, {}
        for st in STRUCTURES:
            out = run_setup(setups[st], thd=thd, wd=wd, ad=ad, na=na, nw=nw, nth=nth, progress=progress)
            th = out[win, 0]
            rms[st] = float(np.sqrt(np.mean(th**2)))
            peak[st] = float(np.max(np.abs(th)))
            if keep_traces:
                traces.setdefault(float(f), {})[st] = (t[win].copy(), th.copy())
        rows.append(VerifyRow(float(f), rms, peak))
        _log.info("verify %g Hz: rms %s urad", f, ", ".join(f"{k} {v * 1e6:.3g}" for k, v in rms.items()))
    settings = {
        "platform": platform.name, "design": design.name, "amplitude_rad": float(amplitude),
        "duration_s": float(duration_s), "transient_s": tr, "seed": int(seed), "noise": bool(noise),
        "discrete": "given" if discrete is not None else "f64 (dualdob.discretize.discretize_design)",
        "spectral_radius": verdicts, "saturation": bool(saturation), "quantization": bool(quantization),
        "fast_hz": fs, "ccd_hz": platform.rates.ccd_hz,
    }
    return VerifyResult(rows=rows, settings=settings, traces=traces)


# ---------------------------------------------------------------------------------------
# Random base motion with a given spectrum (dualdob verify --disturbance-psd)
