"""Synthetic sweeps with known truth (for tests, benchmarks and trying the pipeline).

Two ways of producing a response:

``method="steady"``
    The analytic steady-state sinusoid ``|G(j w)| A cos(w t + arg G)`` of a continuous
    ``G`` (stepped sine only): the FRF truth is exactly ``G(j w)``.
``method="zoh"``
    The input is held (zero-order hold) and the output sampled: ``G`` discretised with
    :func:`dualdob.discretize.discretize_zoh` (state space) and filtered in second-order sections, with
    the transients of every step. The FRF truth is the discrete response ``G_d(e^{j w T})``,
    close to ``G(j w) e^{-j w T/2}`` below ``fs/10`` (see :func:`discrete_truth`).

White Gaussian noise of standard deviation ``noise_sd`` is added to the output.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import scipy.signal

from dualdob.discretize import discretize_zoh
from dualdob.lti import Rational
from dualdob.sweepfile import EXPERIMENTS, Experiment, SweepFile
from dualdob.synthetic import plant_truth
from dualdob.velocity import velocity_object

__all__ = ["stepped_sine", "broadband", "discrete_truth", "synthetic_sweep", "zoh_sos", "zoh_filter"]


def zoh_sos(g: Rational, fs_hz: float) -> tuple[np.ndarray, int]:
    """Second-order sections of the ZOH discretisation of ``g`` at ``fs_hz``, and a delay [samples].

    The sections are those of :func:`dualdob.discretize.discretize_zoh` (state space, matrix
    exponential, never an expanded polynomial); they carry the relative degree themselves, so
    the extra delay is 0 (kept in the signature for the callers that apply one).
    """
    return discretize_zoh(g, fs_hz).sos, 0


def zoh_filter(g: Rational, fs_hz: float, u: np.ndarray) -> np.ndarray:
    """Sampled output of ``g`` driven by the held input ``u`` (exact ZOH discretisation)."""
    sos, d = zoh_sos(g, fs_hz)
    y = scipy.signal.sosfilt(sos, u)
    return np.concatenate([np.zeros(d), y[:y.size - d]]) if d else y


def discrete_truth(g: Rational, fs_hz: float, f_hz: np.ndarray) -> np.ndarray:
    """The ZOH-discrete response of ``g`` at ``f_hz`` (the truth of ``method="zoh"`` data).

    Evaluated from the sections (``scipy.signal.sosfreqz``) of :func:`zoh_sos`;
    :func:`dualdob.discretize.zoh_frequency_response` computes the same from the state space
    without the sections (``C (zI - Ad)^{-1} Bd + D``).
    """
    sos, d = zoh_sos(g, fs_hz)
    f = np.asarray(f_hz, float)
    return scipy.signal.sosfreqz(sos, worN=f, fs=fs_hz)[1] * np.exp(-2j * np.pi * f * d / fs_hz)


def stepped_sine(g: Rational, name: str, freqs_hz: Sequence[float], *, fs_hz: float = 5000.0, amplitude: float = 1.0,
                 settle_s: float = 1.0, min_periods: int = 8, min_window_s: float = 0.2, noise_sd: float = 0.0,
                 seed: int = 0, method: str = "steady") -> Experiment:
    """A stepped-sine experiment through ``g``.

    Each step: ``settle_s`` of settling then an analysis window of
    ``max(min_periods periods, min_window_s)`` rounded up to whole periods.
    """
    rng = np.random.default_rng(seed)
    fr = np.asarray(freqs_hz, float)
    chunks, starts, stops = [], [], []
    n = 0
    for f in fr:
        P = fs_hz / f
        n_set = int(round(settle_s * fs_hz))
        n_per = max(min_periods, int(np.ceil(min_window_s * f)))
        n_win = int(np.ceil(n_per * P))
        t = (np.arange(n_set + n_win) + n) / fs_hz
        chunks.append(amplitude * np.sin(2 * np.pi * f * t))
        starts.append(n + n_set)
        stops.append(n + n_set + n_win)
        n += n_set + n_win
    u = np.concatenate(chunks)
    if method == "steady":
        t = np.arange(n) / fs_hz
        y = np.empty(n)
        for f, a, b in zip(fr, [0] + stops[:-1], stops):
            G = complex(g(2j * np.pi * f))
            y[a:b] = amplitude * np.abs(G) * np.sin(2 * np.pi * f * t[a:b] + np.angle(G))
    elif method == "zoh":
        y = zoh_filter(g, fs_hz, u)
    else:
        raise ValueError(f"method must be 'steady' or 'zoh', not {method!r}")
    y = y + noise_sd * rng.standard_normal(n)
    _, iu, _, ou = EXPERIMENTS.get(name, ("", "", "", ""))
    return Experiment(name=name, fs_hz=fs_hz, excitation="stepped-sine", input=u, output=y, input_units=iu,
                      output_units=ou, step_freq=fr, step_start=np.array(starts), step_stop=np.array(stops))


def broadband(g: Rational, name: str, *, kind: str = "chirp", fs_hz: float = 5000.0, duration_s: float = 20.0,
              f_lo_hz: float = 0.5, f_hi_hz: float = 200.0, amplitude: float = 1.0, noise_sd: float = 0.0,
              seed: int = 0) -> Experiment:
    """A chirp (repeated logarithmic sweeps of 2 s... 10 s), multisine or band-limited noise through ``g`` (ZOH)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * fs_hz))
    t = np.arange(n) / fs_hz
    if kind == "chirp":
        T = min(10.0, duration_s / 4)
        u = amplitude * scipy.signal.chirp(t % T, f_lo_hz, T, f_hi_hz, method="logarithmic")
    elif kind == "multisine":
        T = min(10.0, duration_s / 4)
        fk = np.arange(max(1, int(np.ceil(f_lo_hz * T))), int(f_hi_hz * T) + 1) / T
        ph = rng.uniform(0, 2 * np.pi, fk.size)
        u = np.sum(np.cos(2 * np.pi * fk[:, None] * t[None, :] + ph[:, None]), axis=0) if fk.size < 400 else \
            np.fft.irfft(_spectrum(fk, ph, T, fs_hz), int(round(T * fs_hz)))[np.arange(n) % int(round(T * fs_hz))]
        u = amplitude * u / np.max(np.abs(u))
    elif kind == "noise":
        sos = scipy.signal.butter(4, [f_lo_hz, f_hi_hz], btype="bandpass", fs=fs_hz, output="sos")
        u = scipy.signal.sosfilt(sos, rng.standard_normal(n))
        u = amplitude * u / np.std(u) / 3
    else:
        raise ValueError(f"kind must be chirp, multisine or noise, not {kind!r}")
    y = zoh_filter(g, fs_hz, u) + noise_sd * rng.standard_normal(n)
    _, iu, _, ou = EXPERIMENTS.get(name, ("", "", "", ""))
    return Experiment(name=name, fs_hz=fs_hz, excitation=kind, input=u, output=y, input_units=iu, output_units=ou)


def _spectrum(fk: np.ndarray, ph: np.ndarray, T: float, fs_hz: float) -> np.ndarray:
    N = int(round(T * fs_hz))
    X = np.zeros(N // 2 + 1, complex)
    X[np.round(fk * T).astype(int)] = np.exp(1j * ph) * N / 2
    return X


def synthetic_sweep(Ga: Rational, Ca: Rational, Cv: Rational, *, fs_hz: float = 5000.0,
                    ga_freqs_hz: Sequence[float] | None = None, gv_freqs_hz: Sequence[float] | None = None,
                    accel_noise_sd: float = 0.05, gyro_noise_sd: float = 1e-3, seed: int = 0, method: str = "zoh",
                    **step_kw: Any) -> SweepFile:
    """A two-experiment stepped-sine sweep file of the plant ``Ga`` and velocity loop ``Ca, Cv``.

    ``/truth`` is :func:`dualdob.synthetic.plant_truth` (the simulator's too) with ``seed`` and ``generator``.
    """
    ga_f = np.geomspace(0.5, 200, 40) if ga_freqs_hz is None else np.asarray(ga_freqs_hz, float)
    gv_f = np.geomspace(1, 100, 25) if gv_freqs_hz is None else np.asarray(gv_freqs_hz, float)
    Gv = velocity_object(Ga, Ca, Cv)
    acc = stepped_sine(Ga, "acceleration", ga_f, fs_hz=fs_hz, noise_sd=accel_noise_sd, seed=seed, method=method, **step_kw)
    vel = stepped_sine(Gv, "velocity", gv_f, fs_hz=fs_hz, amplitude=0.01, noise_sd=gyro_noise_sd, seed=seed + 1,
                       method=method, **step_kw)
    truth = {**plant_truth(Ga, Gv), "seed": int(seed), "generator": f"dualdob.sysid.synthetic ({method})"}
    return SweepFile(experiments={"acceleration": acc, "velocity": vel}, truth=truth, source="synthetic")
