"""Phases of a multisine and the minimisation of its crest factor.

The signal of one period is ``x[n] = sum_k A_k cos(2 pi k n / N + phi_k)`` (bins ``k``, amplitudes
``A_k`` in the input's unit, phases ``phi_k`` [rad]), synthesised by one inverse real FFT. Its crest
factor is ``max |x| / rms(x)``: for a given peak (the rig's limit) the power per line, hence the SNR
per line, goes as ``1 / crest^2``.

Crest-factor minimisation (the phases change, the amplitudes do not):

1. **Clipping and projection** (Van der Ouderaa, Schoukens and Renneboog, IEEE Trans. Instrum.
   Meas. 37(2), 1988): clip the period at a fraction of its peak, take the DFT phases of the
   clipped signal at the excited bins, keep the amplitudes; a cheap start that removes the worst
   peaks of a random or Schroeder start.
2. **L_p-norm minimisation towards L-infinity** (Guillaume, Schoukens, Pintelon and Kollar, IEEE
   Trans. Instrum. Meas. 40(6), 1991): minimise ``||x||_p`` over the phases for ``p = 4, 16, 64,
   256, 1024`` in turn, each from the previous optimum; as ``p`` grows ``||x||_p`` tends to the peak
   ``||x||_inf``. Guillaume et al. take Gauss-Newton steps; here each stage is solved by L-BFGS
   (scipy) with the exact gradient, which costs one more FFT: with ``z = x / max|x|``,
   ``d log ||x||_p / d phi_k = -A_k Im(e^{j phi_k} conj(G_k)) / (max|x| sum z^p)`` where ``G`` is the
   DFT of ``z^(p-1)``.

The result is the phases with the smallest crest factor seen by any evaluation of any stage (the
last stage's end is not always the smallest: ``p`` is finite); the rms is fixed by the amplitudes,
so the smallest peak is the smallest crest factor and tracking it costs nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.optimize
from threadpoolctl import threadpool_limits

__all__ = ["crest_factor", "synthesize", "schroeder_phases", "random_phases", "clip_and_project",
           "CrestResult", "minimise_crest", "LP_SCHEDULE",
           "DEFAULT_ITERATIONS"]

#: Exponents of the L_p stages (powers of 2, so ``z^p`` is computed by squaring). The stage at
#: 1024 matters for long periods: ``||x||_p / max|x|`` is at most ``N^(1/p)``, 1.043 for
#: ``N = 50000`` at ``p = 256`` but 1.011 at 1024, so only the last stage ranks the peaks as L-inf does.
LP_SCHEDULE = (4, 16, 64, 256, 1024)
#: L-BFGS iterations per stage by default: 40 brings the issue's 188 log-spaced lines over 1-1000 Hz
#: (10 s at 5 kHz) to a crest factor of 2.295 in about 0.2 s (25 gave 2.325; bench_excite).
DEFAULT_ITERATIONS = 40


def crest_factor(x: np.ndarray) -> float:
    """``max |x| / rms(x)`` [1].

    Examples
    --------
    >>> round(crest_factor(np.sin(2 * np.pi * np.arange(1000) / 100)), 4)
    1.4142
    """
    x = np.asarray(x, float)
    rms = math.sqrt(float(np.mean(x * x)))
    return _peak(x) / rms if rms > 0 else math.inf


def _peak(x: np.ndarray) -> float:
    """``max |x|`` without an array of ``|x|`` (the same value: negation is exact)."""
    return float(max(x.max(), -x.min()))


def synthesize(n_samples: int, bins: np.ndarray, amplitudes: np.ndarray, phases: np.ndarray, *,
               spectrum: np.ndarray | None = None) -> np.ndarray:
    """One period ``sum_k A_k cos(2 pi k n / N + phi_k)``, ``n = 0 .. N-1``.

    ``spectrum``, if given, is a complex buffer of ``N // 2 + 1`` that is zero outside ``bins``
    (a previous call's with the same bins): it is reused instead of a new one.

    Examples
    --------
    >>> x = synthesize(8, np.array([1]), np.array([2.0]), np.array([0.0]))
    >>> np.allclose(x, 2 * np.cos(2 * np.pi * np.arange(8) / 8))
    True
    """
    X = np.zeros(n_samples // 2 + 1, complex) if spectrum is None else spectrum
    X[np.asarray(bins)] = np.asarray(amplitudes, float) * np.exp(1j * np.asarray(phases, float)) * (n_samples / 2)
    return scipy.fft.irfft(X, n_samples)


def schroeder_phases(amplitudes: np.ndarray) -> np.ndarray:
    """Schroeder's phases for lines of powers ``A_k^2`` taken in order (Schroeder, IEEE Trans.
    Inf. Theory 16(1), 1970): ``phi_k = -2 pi sum_{l<k} (k - l) p_l``, ``p_l = A_l^2 / sum A^2``.

    For ``K`` equal lines this is ``-pi k (k - 1) / K`` (``k = 1 .. K``); on lines that are not
    consecutive harmonics it is the generalised formula, applied by line index.

    Examples
    --------
    >>> np.allclose(schroeder_phases(np.ones(4)), -np.pi * np.arange(4) * np.arange(1, 5) / 4)
    True
    """
    p = np.asarray(amplitudes, float) ** 2
    p = p / p.sum()
    K = p.size
    k = np.arange(K)
    # sum_{l<k} (k - l) p_l = k * cumsum(p)[k-1] - cumsum(l p_l)[k-1]
    c0 = np.concatenate([[0.0], np.cumsum(p)[:-1]])
    c1 = np.concatenate([[0.0], np.cumsum(k * p)[:-1]])
    return -2 * np.pi * (k * c0 - c1)


def random_phases(n_lines: int, rng: np.random.Generator) -> np.ndarray:
    """Independent phases uniform on ``[0, 2 pi)`` from ``rng`` (seeded by the caller)."""
    return rng.uniform(0.0, 2 * np.pi, int(n_lines))


def clip_and_project(n_samples: int, bins: np.ndarray, amplitudes: np.ndarray, phases: np.ndarray, *,
                     iterations: int = 30, level: float = 0.9) -> np.ndarray:
    """Clipping-and-projection iterations (module docstring, step 1); returns the best phases seen."""
    ph = np.asarray(phases, float).copy()
    best, best_cf = ph.copy(), math.inf
    X = np.zeros(n_samples // 2 + 1, complex)
    for _ in range(int(iterations)):
        x = synthesize(n_samples, bins, amplitudes, ph, spectrum=X)
        c = crest_factor(x)
        if c < best_cf:
            best, best_cf = ph.copy(), c
        m = _peak(x)
        # clipped in place: x is not needed again, and a fresh period per iteration costs page faults
        ph = np.angle(scipy.fft.rfft(np.clip(x, -level * m, level * m, out=x))[bins])
    return best


def _power_of_two(z: np.ndarray, p: int, out: np.ndarray | None = None) -> np.ndarray:
    out = np.multiply(z, z, out=out)
    for _ in range(int(math.log2(p)) - 1):
        np.multiply(out, out, out=out)
    return out


class _Smallest:
    """The phases of the smallest peak seen by any evaluation (the rms is fixed by the amplitudes,
    so the smallest peak is the smallest crest factor): the L_p optimum of a finite ``p`` is not
    the L-infinity one, and an iterate on the way often has a lower peak than the stage's end."""

    def __init__(self) -> None:
        self.peak = math.inf
        self.phases: np.ndarray | None = None

    def see(self, peak: float, phases: np.ndarray) -> None:
        if peak < self.peak:
            self.peak, self.phases = peak, phases.copy()


def _lp_objective(n_samples: int, bins: np.ndarray, amplitudes: np.ndarray, p: int,  # noqa: ANN202
                  seen: _Smallest | None = None):
    # single precision FFTs: 2-3x faster than double, and the phases only need to move the peak
    # to about 1e-4 (the crest factor is re-evaluated in double precision)
    A = np.asarray(amplitudes, float)
    X = np.zeros(n_samples // 2 + 1, np.complex64)
    scale = A * (n_samples / 2)
    seen = _Smallest() if seen is None else seen
    # z^p and the mask of z != 0 in buffers kept across evaluations, and z in the inverse FFT's
    # own output: each fresh period-sized array costs cache misses, and page faults unless the
    # heap serves it (_heap_for_temporaries). Every value is computed by the same operations as
    # with temporaries, so the iterates (and the designed signal) are the same to the last bit.
    zp = np.empty(n_samples, np.float32)
    nonzero = np.empty(n_samples, bool)

    def f(phi: np.ndarray) -> tuple[float, np.ndarray]:
        e = np.exp(1j * phi)
        X[bins] = scale * e
        z = scipy.fft.irfft(X, n_samples)
        m = _peak(z)
        seen.see(m, phi)
        np.divide(z, np.float32(m), out=z)
        _power_of_two(z, p, out=zp)
        S = float(zp.sum(dtype=np.float64))
        # z^(p-1) = z^p / z in place; where z == 0, z^p is 0 already, and so is z^(p-1)
        np.not_equal(z, 0, out=nonzero)
        np.divide(zp, z, out=zp, where=nonzero)
        G = scipy.fft.rfft(zp)[bins].astype(complex)
        grad = -A * np.imag(e * np.conj(G)) / (m * S)
        return math.log(m) + math.log(S) / p, grad

    return f


def _heap_for_temporaries(n_samples: int) -> None:
    """Let the C allocator serve the minimisation's period-sized temporaries from its heap.

    glibc serves a block above its mmap threshold (128 kB at start) with fresh pages of its own
    mapping, so every FFT output of a long period costs page faults: at ``N = 2^16`` about 50 000
    of them over the L_p stages, measured, as much CPU time as the FFTs. Freeing such a block
    raises the threshold to the block's size (mallopt(3), ``M_MMAP_THRESHOLD``): one untouched
    block of ``64 N`` bytes (at most glibc's 32 MB cap), allocated and freed here, lets the
    temporaries reuse heap pages (under 1000 faults). With another C library it is an allocation
    that is never touched, and no value computed here depends on it.
    """
    np.empty(min(64 * int(n_samples), 32 << 20), np.uint8)


@dataclass(frozen=True)
class CrestResult:
    """Phases after crest-factor minimisation.

    Attributes
    ----------
    phases : ndarray
        [rad], one per bin.
    crest_start, crest_clip, crest : float
        Crest factor of the starting phases, after clipping and projection, and of the result.
    evaluations : int
        Objective evaluations of the L_p stages (each one inverse and one forward FFT).
    method : str
        What was done, for the description file.
    """

    phases: np.ndarray
    crest_start: float
    crest_clip: float
    crest: float
    evaluations: int
    method: str


def minimise_crest(n_samples: int, bins: np.ndarray, amplitudes: np.ndarray, phases: np.ndarray, *,
                   iterations: int = DEFAULT_ITERATIONS, schedule: tuple[int, ...] = LP_SCHEDULE,
                   clip_iterations: int = 30) -> CrestResult:
    """Minimise the crest factor of a multisine over its phases (module docstring).

    Parameters
    ----------
    n_samples : int
        Samples in one period ``N``.
    bins : ndarray of int
        Excited bins.
    amplitudes : ndarray
        Line amplitudes (kept).
    phases : ndarray
        Starting phases [rad] (Schroeder or random).
    iterations : int
        L-BFGS iterations per L_p stage (the cost is about ``2 len(schedule) iterations`` FFTs of
        ``N`` samples).
    schedule : tuple of int
        The exponents ``p`` (powers of 2), in increasing order.
    clip_iterations : int
        Clipping-and-projection iterations before the L_p stages.

    Returns
    -------
    CrestResult

    Examples
    --------
    >>> k = np.arange(1, 41)
    >>> ph0 = schroeder_phases(np.ones(40))
    >>> r = minimise_crest(400, k, np.ones(40), ph0)
    >>> r.crest < r.crest_start
    True
    """
    _heap_for_temporaries(n_samples)
    bins = np.asarray(bins, np.int64)
    A = np.asarray(amplitudes, float)
    ph = np.asarray(phases, float)
    c0 = crest_factor(synthesize(n_samples, bins, A, ph))
    ph = clip_and_project(n_samples, bins, A, ph, iterations=clip_iterations)
    c1 = crest_factor(synthesize(n_samples, bins, A, ph))
    best, best_cf, nev = ph, c1, 0
    if any(p < 2 or p & (p - 1) for p in schedule):
        raise ValueError(f"L_p exponents must be powers of 2 >= 2, got {schedule}")
    # L-BFGS-B's small matrix products on one BLAS thread: with a second OpenBLAS thread and the
    # other core busy, each of its steps took 8 ms instead of microseconds
    seen = _Smallest()
    with threadpool_limits(limits=1, user_api="blas"):
        for p in schedule:
            r = scipy.optimize.minimize(_lp_objective(n_samples, bins, A, p, seen), ph, jac=True, method="L-BFGS-B",
                                        options={"maxiter": int(iterations)})
            nev += int(r.nfev)
            ph = np.mod(r.x, 2 * np.pi)
    for cand in (ph, seen.phases):
        if cand is None:
            continue
        cand = np.mod(cand, 2 * np.pi)
        c = crest_factor(synthesize(n_samples, bins, A, cand))
        if c < best_cf:
            best, best_cf = cand, c
    method = (f"clipping and projection ({clip_iterations} iterations), then L_p-norm minimisation towards "
              f"L-infinity (Guillaume et al. 1991; p = {', '.join(map(str, schedule))}; L-BFGS, {iterations} "
              "iterations per stage)")
    return CrestResult(np.asarray(best, float), c0, c1, best_cf, nev, method)
