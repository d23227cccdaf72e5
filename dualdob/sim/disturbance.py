"""Base disturbances with analytic derivatives (angle, rate, acceleration)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dualdob.errors import SpecificationError

__all__ = ["SineDisturbance", "MultiSineDisturbance", "RandomPhaseMultisine", "as_disturbance"]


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


@dataclass(frozen=True)
class RandomPhaseMultisine:
    r"""Random base motion with a given one-sided angle PSD: a random-phase multisine.

    Lines at ``f_k = k / period_s`` inside the spectrum's range, amplitudes
    ``A_k = sqrt(2 S_theta(f_k) w_k)`` and phases uniform in ``[0, 2 pi)`` from
    ``numpy.random.default_rng(seed)``: ``th_d(t) = sum_k A_k sin(2 pi f_k t + phi_k)``.
    Each line carries the power ``S_theta(f_k) w_k`` of its slice (``w_k = df = 1/period_s``,
    half of it for a line on an edge of the range: the trapezoidal rule), so the signal has
    the PSD (as a quadrature), is periodic with ``period_s`` and, over any whole
    period, its RMS through a linear system ``E`` is ``sqrt(sum_k |E(f_k)|^2 A_k^2 / 2)``
    whatever the phases; the phases make it a random process (Schoukens, Pintelon and
    Rolain, "Mastering System Identification in 100 Exercises", 2012, Sec. 2.2).

    On a uniform time grid whose period holds a whole number ``P`` of samples (the case of every
    caller: ``t = arange(N) / fs`` with ``period_s = P / fs``) the lines fall on the bins of a
    length-``P`` DFT, ``2 pi f_k dt = 2 pi k / P``, so one period is an inverse FFT,

        ``sum_k A_k exp(j (2 pi k n / P + phi_k')) = P ifft(X)[n]``,  ``X[k] = A_k exp(j phi_k')``,

    with ``phi_k' = phi_k + 2 pi f_k t_0`` for a grid starting at ``t_0``; the angle is its
    imaginary part, the rate the real part of the same sum with ``A_k w_k``, the acceleration
    minus the imaginary part with ``A_k w_k^2``, and the record repeats the period. That is
    ``O(P log P)`` instead of ``O(N K)`` for ``K`` lines; other grids use the direct sum.

    Attributes
    ----------
    freq_hz, amplitude_rad, phase_rad : ndarray
        The lines [Hz], [rad], [rad].
    period_s : float or None
        The period the lines are harmonics of [s] (``None``: unknown, direct sum only).
    """

    freq_hz: np.ndarray
    amplitude_rad: np.ndarray
    phase_rad: np.ndarray
    period_s: "float | None" = None

    @classmethod
    def from_psd(cls, psd, period_s: float, seed: "int | np.random.SeedSequence") -> "RandomPhaseMultisine":  # noqa: ANN001
        """Lines of ``psd`` (:class:`dualdob.psdfile.DisturbancePSD`) at multiples of ``1/period_s``."""
        if not (np.isfinite(period_s) and period_s > 0):
            raise SpecificationError(f"multisine period must be a positive number of seconds, got {period_s!r}")
        lo, hi = psd.range_hz
        k = np.arange(int(np.ceil(lo * period_s - 1e-9)), int(np.floor(hi * period_s + 1e-9)) + 1)
        k = k[k > 0]
        if k.size == 0:
            raise SpecificationError(f"{psd.source}: its range {lo:g}-{hi:g} Hz holds no multiple of 1/{period_s:g} s; "
                                     f"use a longer duration")
        f = k / period_s
        w = np.full(f.size, 1.0 / period_s)
        # lines on the range's own edges carry half a slice (trapezoidal rule): a line at the
        # band edge of a spectrum that is zero beyond it stands for the inner half only
        w[0] *= 0.5 if abs(f[0] - lo) <= 1e-9 * lo else 1.0
        w[-1] *= 0.5 if abs(f[-1] - hi) <= 1e-9 * hi else 1.0
        amp = np.sqrt(2.0 * psd.angle_psd(f) * w)
        ph = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, f.size)
        return cls(f, amp, ph, float(period_s))

    def _bins(self, t: np.ndarray) -> "tuple[int, np.ndarray] | None":
        """``(P, k)`` when ``t`` is a uniform grid with ``P`` samples per period and the lines on
        DFT bins ``k < P/2``; ``None`` otherwise."""
        if self.period_s is None or t.size < 2:
            return None
        dt = (t[-1] - t[0]) / (t.size - 1)
        if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > 1e-9 * dt:
            return None
        P = int(round(self.period_s / dt))
        k = np.rint(self.freq_hz * self.period_s).astype(int)
        if (P < 2 or abs(self.period_s / dt - P) > 1e-9 * P or np.any(np.abs(self.freq_hz * self.period_s - k) > 1e-9 * k)
                or np.any(2 * k >= P)):
            return None
        return P, k

    def signals(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angle [rad], rate [rad/s] and acceleration [rad/s^2] at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        bins = self._bins(t)
        wk = 2 * np.pi * self.freq_hz
        if bins is not None:
            P, k = bins
            X = np.zeros((3, P), dtype=complex)
            line = self.amplitude_rad * np.exp(1j * (self.phase_rad + wk * t[0]))
            X[0, k], X[1, k], X[2, k] = line, line * wk, line * wk * wk
            z = P * np.fft.ifft(X, axis=1)
            idx = np.arange(t.size) % P
            return z[0].imag[idx], z[1].real[idx], -z[2].imag[idx]
        th, w, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        for i in range(0, self.freq_hz.size, 64):  # blocks of lines: memory (64 x len(t))
            wb = wk[i:i + 64, None]
            ph = wb * t[None, :] + self.phase_rad[i:i + 64, None]
            A = self.amplitude_rad[i:i + 64, None]
            s, c = np.sin(ph), np.cos(ph)
            th += np.sum(A * s, axis=0)
            w += np.sum(A * wb * c, axis=0)
            a -= np.sum(A * wb * wb * s, axis=0)
        return th, w, a


def as_disturbance(d: "SineDisturbance | MultiSineDisturbance | Sequence[SineDisturbance] | None"):
    """Normalise the ``disturbance`` argument (``None`` means no base motion)."""
    if d is None or isinstance(d, (SineDisturbance, MultiSineDisturbance, RandomPhaseMultisine)):
        return d
    if isinstance(d, (list, tuple)) and all(isinstance(c, SineDisturbance) for c in d):
        return MultiSineDisturbance(tuple(d))
    raise SpecificationError(f"disturbance must be a SineDisturbance, a list of them, or None; got {type(d).__name__}")
