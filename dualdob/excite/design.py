"""Excitation signals: multisines (full, odd, odd-odd), stepped sine, chirp, as one typed record.

* ``multisine``: the lines of a :class:`~dualdob.excite.lines.LineGrid`, Schroeder or random
  phases, then crest-factor minimisation (:mod:`dualdob.excite.crest`); periodic, ``periods``
  repeats.
* ``odd``, ``odd-odd``: random-phase multisines on the odd or ``4 m + 1`` bins, for the
  nonlinear-distortion analysis (random phases are what the best-linear-approximation theory
  assumes, so they are not optimised unless asked).
* ``stepped-sine``: a step table (log-spaced steps, each settled then measured over whole periods).
* ``chirp``: a logarithmic sweep (``scipy.signal.chirp``).

Every multisine is scaled so that its peak is ``amplitude`` (the rig's limit, in the input's
unit): the line amplitudes follow from the crest factor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dualdob.errors import SpecificationError

from .crest import DEFAULT_ITERATIONS, crest_factor, minimise_crest, random_phases, schroeder_phases, synthesize
from .lines import LineGrid

__all__ = ["KINDS", "MULTISINE_KINDS", "StepTable", "Excitation", "design_multisine", "stepped_sine", "chirp",
           "shaped_amplitudes"]

MULTISINE_KINDS = ("multisine", "odd", "odd-odd")
KINDS = (*MULTISINE_KINDS, "stepped-sine", "chirp")


@dataclass(frozen=True)
class StepTable:
    """Steps of a stepped sine: frequency [Hz] and analysis window ``[start, stop)`` [samples]."""

    freq_hz: np.ndarray
    start: np.ndarray
    stop: np.ndarray


@dataclass(frozen=True)
class Excitation:
    """A designed excitation.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    fs_hz : float
        Sample rate [Hz].
    x : ndarray
        One period (multisines) or the whole signal (stepped sine, chirp), input unit.
    periods : int
        Repeats of ``x`` to play (1 for stepped sine and chirp).
    peak : float
        ``max |x|`` [input unit].
    grid : LineGrid or None
        The excited lines (multisines).
    amplitudes, phases : ndarray or None
        Per line: amplitude [input unit] and phase [rad] of ``A cos(2 pi f t + phi)``.
    steps : StepTable or None
    method : str
        How the phases were chosen (or the sweep made), in words.
    crest_start : float or None
        Crest factor of the starting phases (multisines), for comparison with :attr:`crest`.
    seed : int
    notes : tuple of str
    """

    kind: str
    fs_hz: float
    x: np.ndarray
    periods: int
    peak: float
    grid: LineGrid | None = None
    amplitudes: np.ndarray | None = None
    phases: np.ndarray | None = None
    steps: StepTable | None = None
    method: str = ""
    crest_start: float | None = None
    seed: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def crest(self) -> float:
        """Crest factor of ``x`` [1]."""
        return crest_factor(self.x)

    @property
    def signal(self) -> np.ndarray:
        """What the rig plays: ``x`` repeated ``periods`` times."""
        return np.tile(self.x, self.periods)

    @property
    def duration_s(self) -> float:
        """Length of :attr:`signal` [s]."""
        return self.x.size * self.periods / self.fs_hz

    def line_dft(self) -> np.ndarray | None:
        """DFT of one period at the excited bins (``N A e^{j phi} / 2``), or None."""
        if self.grid is None:
            return None
        return self.amplitudes * np.exp(1j * self.phases) * (self.grid.period_samples / 2)

    def to_json(self) -> dict[str, Any]:
        """The description (no samples) for the files that travel with the signal."""
        d: dict[str, Any] = {"kind": self.kind, "fs_hz": self.fs_hz, "periods": self.periods,
                             "samples": int(self.x.size), "peak": self.peak, "crest_factor": self.crest,
                             "method": self.method, "seed": self.seed, "duration_s": self.duration_s,
                             "notes": list(self.notes)}
        if self.crest_start is not None:
            d["crest_factor_start"] = self.crest_start
        if self.grid is not None:
            d.update({"period_samples": self.grid.period_samples, "df_hz": self.grid.df_hz,
                      "family": self.grid.family, "band_hz": list(self.grid.band_hz),
                      "n_lines": int(self.grid.bins.size)})
        if self.steps is not None:
            d["n_steps"] = int(self.steps.freq_hz.size)
        return d


def shaped_amplitudes(gain: np.ndarray) -> np.ndarray:
    """Relative line amplitudes ``1 / |G|`` (normalised to a largest of 1) so that every line of
    the output has the same amplitude, hence the same SNR under white output noise.

    Examples
    --------
    >>> shaped_amplitudes(np.array([2.0, 0.5, 1.0])).tolist()
    [0.25, 1.0, 0.5]
    """
    g = np.abs(np.asarray(gain, complex))
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise SpecificationError.on("shape", "the model's response is zero or not finite at a designed line; "
                                    "choose a band where the model has gain")
    a = 1.0 / g
    return a / a.max()


def design_multisine(grid: LineGrid, amplitude: float, *, kind: str = "multisine", phases: str | None = None,
                     optimise: bool | None = None, relative_amplitudes: np.ndarray | None = None,
                     periods: int = 1, seed: int = 0, iterations: int = DEFAULT_ITERATIONS) -> Excitation:
    """A multisine on ``grid`` with peak ``amplitude``.

    Parameters
    ----------
    grid : LineGrid
    amplitude : float
        Peak of the signal [input unit], > 0.
    kind : {"multisine", "odd", "odd-odd"}
        Recorded; ``odd``/``odd-odd`` need a grid of that family.
    phases : {"schroeder", "random"}, optional
        Starting phases; default ``schroeder`` for ``multisine``, ``random`` for the odd kinds.
    optimise : bool, optional
        Minimise the crest factor; default True for ``multisine``, False for the odd kinds.
    relative_amplitudes : ndarray, optional
        Shape of the line amplitudes (e.g. :func:`shaped_amplitudes`); default flat.
    periods : int
        Periods to play.
    seed : int
        Seed of the random phases.
    iterations : int
        L-BFGS iterations per L_p stage of the crest-factor minimisation.

    Raises
    ------
    SpecificationError
        Zero or negative amplitude, no period, a kind that does not match the grid.

    Examples
    --------
    >>> from dualdob.excite.lines import line_grid
    >>> e = design_multisine(line_grid((5.0, 1000.0), 5000.0, period_s=0.2), 1.0)
    >>> round(e.peak, 12), e.crest < 1.5
    (1.0, True)
    """
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise SpecificationError.on("amplitude", f"{amplitude!r} must be a positive peak value in the input's unit")
    if int(periods) < 1:
        raise SpecificationError.on("periods", f"{periods!r} must be at least 1")
    if kind not in MULTISINE_KINDS:
        raise SpecificationError(f"kind {kind!r} is not a multisine; use one of {', '.join(MULTISINE_KINDS)}")
    want = {"multisine": "full", "odd": "odd", "odd-odd": "odd-odd"}[kind]
    if grid.family != want:
        raise ValueError(f"a {kind} multisine needs a {want} line grid, got {grid.family}")
    phases = phases or ("schroeder" if kind == "multisine" else "random")
    optimise = (kind == "multisine") if optimise is None else bool(optimise)
    K = grid.bins.size
    A = np.ones(K) if relative_amplitudes is None else np.asarray(relative_amplitudes, float)
    if A.shape != (K,):
        raise ValueError(f"relative_amplitudes has shape {A.shape}, expected ({K},)")
    rng = np.random.default_rng(int(seed))
    if phases == "schroeder":
        ph = schroeder_phases(A)
    elif phases == "random":
        ph = random_phases(K, rng)
    else:
        raise SpecificationError.on("phases", f"{phases!r} is unknown; use schroeder or random")
    N = grid.period_samples
    c0 = crest_factor(synthesize(N, grid.bins, A, ph))
    method = f"{phases} phases"
    if optimise and K > 1:
        r = minimise_crest(N, grid.bins, A, ph, iterations=iterations)
        ph = r.phases
        method += f", then {r.method}"
    x = synthesize(N, grid.bins, A, ph)
    scale = amplitude / float(np.max(np.abs(x)))
    notes = []
    if relative_amplitudes is not None:
        notes.append("line amplitudes shaped by a prior model: equal output amplitude at every line")
    return Excitation(kind, grid.fs_hz, x * scale, int(periods), float(amplitude), grid, A * scale,
                      np.mod(ph, 2 * np.pi), None, method, c0, int(seed), tuple(notes))


def stepped_sine(f0: float, f1: float, n_steps: int, amplitude: float, fs: float, *, settle_periods: float = 1.0,
                 settle_s: float = 0.25, measure_periods: int = 4, measure_s: float = 0.4) -> Excitation:
    """Log-spaced stepped sine: each step settles ``max(settle_periods/f, settle_s)`` [s], then is
    analysed over the fewest whole periods lasting ``>= measure_periods/f`` and ``>= measure_s``.

    Each step starts at phase 0 at its own first sample.

    Examples
    --------
    >>> e = stepped_sine(1.0, 10.0, 3, 0.5, 1000.0)
    >>> e.steps.freq_hz.round(3).tolist(), round(e.peak, 3)
    ([1.0, 3.162, 10.0], 0.5)
    """
    freqs = np.geomspace(f0, f1, n_steps)
    parts, starts, stops = [], [], []
    n = 0
    for f in freqs:
        ns = int(math.ceil(max(settle_periods / f, settle_s) * fs))
        periods = max(measure_periods, int(math.ceil(measure_s * f)))
        nm = int(math.ceil(periods * fs / f - 1e-9))  # whole periods: never a sample short
        k = np.arange(ns + nm)
        parts.append(amplitude * np.sin(2 * np.pi * f * k / fs))
        starts.append(n + ns)
        stops.append(n + ns + nm)
        n += ns + nm
    x = np.concatenate(parts)
    return Excitation("stepped-sine", float(fs), x, 1, float(np.max(np.abs(x))),
                      steps=StepTable(freqs, np.array(starts, np.int64), np.array(stops, np.int64)),
                      method=f"{n_steps} log-spaced steps {f0:g}-{f1:g} Hz, settle max({settle_periods:g}/f, "
                             f"{settle_s:g} s), measure >= max({measure_periods}/f, {measure_s:g} s) in whole periods")


def chirp(f0: float, f1: float, duration_s: float, amplitude: float, fs: float) -> Excitation:
    """Logarithmic chirp from ``f0`` to ``f1`` [Hz] over ``duration_s`` [s] (``scipy.signal.chirp``).

    Examples
    --------
    >>> chirp(1.0, 100.0, 2.0, 0.3, 1000.0).x.size
    2000
    """
    # scipy.signal is heavy (HEAVY_IMPORTS), and of the designs only the chirp uses it
    import scipy.signal

    t = np.arange(int(round(duration_s * fs))) / fs
    x = amplitude * scipy.signal.chirp(t, f0, duration_s, f1, method="logarithmic")
    return Excitation("chirp", float(fs), x, 1, float(np.max(np.abs(x))),
                      method=f"logarithmic chirp {f0:g}-{f1:g} Hz over {duration_s:g} s")


def with_periods(e: Excitation, periods: int) -> Excitation:
    """``e`` played ``periods`` times."""
    return replace(e, periods=int(periods))
