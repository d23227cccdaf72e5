"""Base disturbances with analytic derivatives (angle, rate, acceleration)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dualdob.errors import SpecificationError

__all__ = ["SineDisturbance", "MultiSineDisturbance", "as_disturbance"]


@dataclass(frozen=True)
class SineDisturbance:
    """``th_d(t) = amplitude sin(2 pi freq_hz t + phase_rad)`` [rad].

    Attributes
    ----------
    amplitude_rad : float
        Amplitude [rad], > 0.
    freq_hz : float
        Frequency [Hz], > 0.
    phase_rad : float
    """

    amplitude_rad: float
    freq_hz: float
    phase_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.amplitude_rad) and self.amplitude_rad > 0):
            raise SpecificationError(f"disturbance amplitude must be a positive number of rad, got {self.amplitude_rad!r}")
        if not (np.isfinite(self.freq_hz) and self.freq_hz > 0):
            raise SpecificationError(f"disturbance frequency must be a positive number of Hz, got {self.freq_hz!r}")

    def signals(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angle [rad], rate [rad/s] and acceleration [rad/s^2] at times ``t`` [s]."""
        w = 2 * np.pi * self.freq_hz
        ph = w * t + self.phase_rad
        s, c = np.sin(ph), np.cos(ph)
        A = self.amplitude_rad
        return A * s, A * w * c, -A * w * w * s


@dataclass(frozen=True)
class MultiSineDisturbance:
    """A sum of :class:`SineDisturbance` components."""

    components: tuple[SineDisturbance, ...]

    def signals(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angle [rad], rate [rad/s] and acceleration [rad/s^2] at times ``t`` [s]."""
        th, w, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        for c in self.components:
            x, y, z = c.signals(t)
            th += x
            w += y
            a += z
        return th, w, a


def as_disturbance(d: "SineDisturbance | MultiSineDisturbance | Sequence[SineDisturbance] | None"):
    """Normalise the ``disturbance`` argument (``None`` means no base motion)."""
    if d is None or isinstance(d, (SineDisturbance, MultiSineDisturbance)):
        return d
    if isinstance(d, (list, tuple)) and all(isinstance(c, SineDisturbance) for c in d):
        return MultiSineDisturbance(tuple(d))
    raise SpecificationError(f"disturbance must be a SineDisturbance, a list of them, or None; got {type(d).__name__}")
