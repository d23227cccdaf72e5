"""Nonparametric FRF estimates from an :class:`~dualdob.sweepfile.Experiment`.

Stepped sine (per-step sine correlation)
    Each step's analysis window ``[step_start, step_stop)`` (the settled part of the step) is cut
    into ``K`` blocks of ``m`` whole periods (``K`` near ``max_blocks``, :func:`step_blocks`; block edges at rounded
    multiples of ``m fs/f``). In each block the three-parameter least-squares sine fit
    ``x ~ a cos(w t) + b sin(w t) + c`` (``t`` = absolute sample time, so phases agree between
    blocks) gives the complex amplitude ``X = a - j b`` of input and output, and
    ``H_k = Y_k / U_k``. The line is ``H = mean_k H_k``, its variance (of the mean)
    ``sum_k |H_k - H|^2 / (K (K - 1))``: the spread of repeated periods, which includes
    whatever the noise really is (coloured, drifting). With white output noise of variance
    ``s^2`` and a noise-free input of amplitude ``|U|`` over ``N`` samples the expected value is
    ``4 s^2 / (N |U|^2)`` (each of ``a``, ``b`` has variance ``2 s^2/N``), which the tests check.

Chirp, multisine, noise (H1, Welch)
    Hann segments of ``nperseg`` samples, 50 % overlap, mean removed; segments holding clipped
    samples are dropped. ``H1 = S_uy / S_uu``, coherence ``|S_uy|^2 / (S_uu S_yy)``. The
    residual power ``S_yy - |S_uy|^2/S_uu`` (times ``n/(n - 1)``) estimates the noise power per
    segment, so ``var(H1) = (S_yy - |S_uy|^2/S_uu) / ((n - 1) S_uu) * 1.056`` (the factor is
    ``1 + 2 rho^2`` for the correlation ``rho = 0.167`` of 50 %-overlapped Hann segments),
    equivalently ``|H|^2 (1 - gamma^2) / (gamma^2 n)`` to first order.

Periodic (multisine with a known period ``period_samples``)
    The record is cut into ``P`` whole periods (a trailing partial period is dropped); each
    period's DFT (no window: a whole period has no leakage) gives ``U_p, Y_p`` on the excited
    bins: the designed ones when the experiment carries ``excited_bins`` (a file from
    ``dualdob excite``), else those whose input power is within ``min_input_db`` of its peak and
    20 dB above the floor: the median bin, or, when most bins are excited (a multisine on every
    bin of a wide band, whose median bin is itself excited), the level below the first 20 dB gap
    in the sorted bin powers.
    ``H = mean_p Y_p / mean_p U_p``.
    With ``P >= 2`` the variance comes from the spread of the per-period ``H_p`` as for stepped
    sine. With one period it comes from the non-excited bins next to each excited one
    (nonparametric noise estimate, Pintelon & Schoukens): with noise powers ``s_y^2``,
    ``s_u^2`` and cross power ``s_yu`` averaged over the ``n_noise`` nearest non-excited bins,
    ``var(H_k) = (s_y^2 + |H_k|^2 s_u^2 - 2 Re(conj(H_k) s_yu)) / |U_k|^2``.

Exclusions: lines with coherence below ``coherence_min``, steps with clipped samples, steps
with fewer than two whole periods; each with its reason. Clipping: a record's extreme value
counts as a rail when it is held for at least ``clip_run`` consecutive samples; a stepped-sine
step is clipped when its window touches a rail and its sine fit overshoots that rail by more
than 1 % of its amplitude (a quantised but unclipped sine does not).
"""

from __future__ import annotations

import math

import numpy as np

from dualdob.sweepfile import Experiment

from .closedloop import indirect_frf
from .distortion import distortion_lines
from .errors import IdentificationError
from .frfrecord import H1_OVERLAP_FACTOR, FRFEstimate, default_nperseg, log_thin

# the record and the shared primitives are re-exported: this is where callers of estimate_frf find them
__all__ = ["FRFEstimate", "estimate_frf", "step_blocks", "whole_periods", "MAX_BLOCKS", "rails",
           "H1_OVERLAP_FACTOR", "default_nperseg", "log_thin"]


def rails(x: np.ndarray, clip_run: int = 3) -> tuple[float | None, float | None]:
    """``(low, high)`` rail values of ``x`` (held for >= ``clip_run`` samples), ``None`` if absent."""
    out: list[float | None] = []
    span = float(np.max(x) - np.min(x)) or 1.0
    for v in (float(np.min(x)), float(np.max(x))):
        at = np.abs(x - v) <= 1e-9 * span
        if at.sum() < clip_run:
            out.append(None)
            continue
        # longest run of True
        d = np.diff(np.concatenate([[0], at.astype(np.int8), [0]]))
        runs = np.flatnonzero(d == -1) - np.flatnonzero(d == 1)
        out.append(v if runs.max() >= clip_run else None)
    return out[0], out[1]


def whole_periods(window_samples: int, period_samples: float) -> int:
    """Whole periods of ``period_samples`` (not an integer in general) in a window, allowing for
    the rounding of the window to whole samples.

    Examples
    --------
    >>> whole_periods(1000, 250.0), whole_periods(999, 250.0)
    (4, 3)
    """
    return int(math.floor(window_samples / period_samples + 1e-6))


#: Most blocks per stepped-sine step by default (the variance of a line rests on ``2 (K - 1)`` degrees of freedom).
MAX_BLOCKS = 16


def step_blocks(n_periods: int, max_blocks: int = MAX_BLOCKS) -> tuple[int, int]:
    """Blocks ``K`` of ``m`` whole periods that a stepped-sine step of ``n_periods`` whole periods
    is cut into (module docstring): ``m = n // min(n, max_blocks)``, ``K = n // m``, so ``K`` may
    exceed ``max_blocks`` by less than a factor 2 (31 periods: 31 blocks of 1).

    Examples
    --------
    >>> step_blocks(4), step_blocks(31), step_blocks(40)
    ((4, 1), (31, 1), (20, 2))
    """
    m = n_periods // min(n_periods, max_blocks)
    return n_periods // m, m


def _sine_fit(x: np.ndarray, n0: int, w_per_sample: float) -> tuple[complex, float]:
    """Three-parameter sine fit; returns (complex amplitude a - j b, offset c)."""
    n = np.arange(n0, n0 + x.size, dtype=float)
    ph = w_per_sample * n
    A = np.column_stack([np.cos(ph), np.sin(ph), np.ones_like(ph)])
    (a, b, c), *_ = np.linalg.lstsq(A, x, rcond=None)
    return complex(a, -b), float(c)


def _stepped_sine(e: Experiment, max_blocks: int, clip_run: int, detect_clipping: bool) -> FRFEstimate:
    fs = float(e.fs_hz)
    u, y = e.input, e.output
    rails_u = rails(u, clip_run) if detect_clipping else (None, None)
    rails_y = rails(y, clip_run) if detect_clipping else (None, None)
    fl, Hl, vl, nl, ex = [], [], [], [], []
    for f, s0, s1 in zip(e.step_freq, e.step_start, e.step_stop):
        f, s0, s1 = float(f), int(s0), int(s1)
        P = fs / f
        n_per = whole_periods(s1 - s0, P)
        if n_per < 2:
            ex.append({"freq_hz": f, "reason": f"fewer than 2 whole periods in the analysis window ({(s1 - s0) / P:.2f})"})
            continue
        K, m = step_blocks(n_per, max_blocks)
        wps = 2 * np.pi * f / fs
        Hk = np.empty(K, complex)
        clipped = ""
        for k in range(K):
            a, b = s0 + int(round(k * m * P)), s0 + int(round((k + 1) * m * P))
            U, cu = _sine_fit(u[a:b], a, wps)
            Y, cy = _sine_fit(y[a:b], a, wps)
            for name, x, X, c, (lo, hi) in (("input", u[a:b], U, cu, rails_u), ("output", y[a:b], Y, cy, rails_y)):
                amp = abs(X)
                if hi is not None and np.any(x >= hi) and c + amp > hi + 0.01 * amp:
                    clipped = f"clipped {name} (held at {hi:.6g})"
                if lo is not None and np.any(x <= lo) and c - amp < lo - 0.01 * amp:
                    clipped = f"clipped {name} (held at {lo:.6g})"
            if U == 0:
                clipped = clipped or "no input signal at the step frequency"
            Hk[k] = Y / U if U != 0 else np.nan
        if clipped:
            ex.append({"freq_hz": f, "reason": clipped})
            continue
        H = Hk.mean()
        fl.append(f)
        Hl.append(H)
        vl.append(float(np.sum(np.abs(Hk - H) ** 2) / (K * (K - 1))))
        nl.append(K)
    short = [x for x in ex if x["reason"].startswith("fewer than 2 whole periods")]
    if not fl and ex and len(short) == len(ex):
        f0, s0, s1 = float(e.step_freq[0]), int(e.step_start[0]), int(e.step_stop[0])
        raise IdentificationError.on(
            None, f"{e.name}: at fs = {fs:g} Hz no step window holds 2 whole periods (the {f0:g} Hz step: {s1 - s0} samples "
            f"= {(s1 - s0) * f0 / fs:.3g} periods); the sampling rate is likely wrong: check the group's fs attribute "
            "(or {fs_hz}) against the rate the samples were taken at")
    order = np.argsort(fl)
    return FRFEstimate(e.name, "stepped-sine", np.asarray(fl, float)[order], np.asarray(Hl, complex)[order],
                       np.asarray(vl, float)[order], None, np.asarray(nl)[order], tuple(ex))


def _h1(e: Experiment, nperseg: int | None, coherence_min: float, max_lines: int, clip_run: int,
        detect_clipping: bool, min_input_db: float) -> FRFEstimate:
    fs = float(e.fs_hz)
    u, y = e.input, e.output
    N = u.size
    if nperseg is None:
        nperseg = default_nperseg(N)
    if nperseg > N:
        raise IdentificationError(f"{e.name}: record of {N} samples is shorter than one Welch segment ({nperseg}); "
                                  "record longer or lower nperseg")
    step = nperseg // 2
    U = np.lib.stride_tricks.sliding_window_view(u, nperseg)[::step]
    Y = np.lib.stride_tricks.sliding_window_view(y, nperseg)[::step]
    notes = []
    if detect_clipping:
        bad = np.zeros(U.shape[0], bool)
        for x, seg in ((u, U), (y, Y)):
            lo, hi = rails(x, clip_run)
            if hi is not None:
                bad |= np.any(seg >= hi, axis=1)
            if lo is not None:
                bad |= np.any(seg <= lo, axis=1)
        if bad.all():
            raise IdentificationError(f"{e.name}: every Welch segment holds clipped samples (signal held at its "
                                      "extreme); lower the excitation amplitude and measure again")
        if bad.any():
            notes.append(f"{int(bad.sum())} of {bad.size} Welch segments dropped for clipped samples")
        U, Y = U[~bad], Y[~bad]
    n = U.shape[0]
    if n < 4:
        raise IdentificationError(f"{e.name}: only {n} usable Welch segments of {nperseg} samples; the H1 estimate "
                                  "needs at least 4: record longer or pass a smaller nperseg")
    win = np.hanning(nperseg + 1)[:-1]
    Fu = np.fft.rfft((U - U.mean(axis=1, keepdims=True)) * win, axis=1)
    Fy = np.fft.rfft((Y - Y.mean(axis=1, keepdims=True)) * win, axis=1)
    Suu = np.mean(np.abs(Fu) ** 2, axis=0)
    Syy = np.mean(np.abs(Fy) ** 2, axis=0)
    Suy = np.mean(np.conj(Fu) * Fy, axis=0)
    f = np.fft.rfftfreq(nperseg, 1 / fs)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = Suy / Suu
        coh = np.clip(np.abs(Suy) ** 2 / (Suu * Syy), 0.0, 1.0)
        var = np.maximum(Syy - np.abs(Suy) ** 2 / Suu, 0.0) / ((n - 1) * Suu) * H1_OVERLAP_FACTOR
    excited = (Suu >= Suu[2:].max() * 10 ** (min_input_db / 10)) & (np.arange(f.size) >= 2) & np.isfinite(H)
    if not excited.any():
        raise IdentificationError(f"{e.name}: the input carries no power; nothing to estimate")
    notes.append(f"H1 with {n} Hann segments of {nperseg} samples ({fs / nperseg:.4g} Hz resolution); "
                 f"{int((~excited).sum())} lines without excitation (input more than {-min_input_db:g} dB below its peak) dropped")
    idx = np.flatnonzero(excited)
    low = coh[idx] < coherence_min
    ex = [{"freq_hz": float(f[i]), "reason": f"low coherence {coh[i]:.2f} < {coherence_min:g}"} for i in idx[low]]
    idx = idx[~low]
    if idx.size > max_lines:
        pick = log_thin(f[idx], max_lines)
        notes.append(f"{idx.size} good lines thinned to {pick.size} log-spaced lines (max_lines)")
        idx = idx[pick]
    return FRFEstimate(e.name, "h1", f[idx], H[idx], var[idx], coh[idx], np.full(idx.size, n), tuple(ex), tuple(notes))


def _excited_bins(pw: np.ndarray, min_input_db: float) -> np.ndarray:
    """Bins holding the input's power: within ``min_input_db`` of the peak and 20 dB above the
    floor. The floor is the median bin when that lies more than 20 dB below the peak (as usual,
    fewer than half the bins are excited); otherwise most bins are excited (a multisine on every
    bin of a wide band) and the floor is the level below the first gap of more than 20 dB in the
    sorted powers, if any."""
    cand = (pw >= pw.max() * 10 ** (min_input_db / 10)) & (pw > 0)
    cand[0] = False
    med = float(np.median(pw[1:]))
    if med < 0.01 * pw.max():
        return cand & (pw >= 100 * med)
    idx = np.flatnonzero(cand)
    if idx.size < 2:
        return cand
    p = np.sort(pw[idx])[::-1]
    gaps = np.flatnonzero(p[:-1] > 100.0 * p[1:])
    if gaps.size:
        cand &= pw >= p[gaps[0]]
    return cand


def _periodic(e: Experiment, period: int, min_input_db: float, n_noise: int = 6,
              bins: np.ndarray | None = None) -> FRFEstimate:
    fs = float(e.fs_hz)
    u, y = e.input, e.output
    P = u.size // period
    if P < 1:
        raise IdentificationError(f"{e.name}: period of {period} samples is longer than the record ({u.size})")
    U = np.fft.rfft(u[:P * period].reshape(P, period), axis=1)
    Y = np.fft.rfft(y[:P * period].reshape(P, period), axis=1)
    f = np.fft.rfftfreq(period, 1 / fs)
    Um, Ym = U.mean(axis=0), Y.mean(axis=0)
    pw = np.abs(Um) ** 2
    pw[0] = 0.0
    if bins is not None:
        exc = np.zeros(pw.size, bool)
        exc[bins] = True
        odd_only = bool(np.all(bins % 2 == 1))
        if not np.any(pw[bins] > 0):
            raise IdentificationError(f"{e.name}: the input carries no power at the designed lines; check that the "
                                      "input is the designed excitation and the period is the designed one")
    else:
        exc = _excited_bins(pw, min_input_db)
        # an odd-harmonic excitation (odd bins hold > 100x the power of the even ones, e.g. a record
        # whose second half is minus its first) excites only the odd bins and leaves the even ones
        # to measure the noise
        odd = np.arange(pw.size) % 2 == 1
        odd_only = bool(pw[odd].sum() > 100 * pw[~odd][1:].sum())
        if odd_only:
            exc &= odd
        exc[0] = False
        if not exc.any() or pw.max() == 0:
            raise IdentificationError(f"{e.name}: the input carries no power; nothing to estimate")
    k = np.flatnonzero(exc)
    H = Ym[k] / Um[k]
    notes = [f"periodic DFT over {P} period(s) of {period} samples ({fs / period:.4g} Hz line spacing); "
             f"{k.size} excited lines" + (" (as designed)" if bins is not None else "")
             + (" (odd harmonics only; even lines measure the noise)" if odd_only else "")]
    if P >= 2:
        Hp = Y[:, k] / U[:, k]
        var = np.sum(np.abs(Hp - Hp.mean(axis=0)) ** 2, axis=0) / (P * (P - 1))
        H = Hp.mean(axis=0)
        nav = np.full(k.size, P)
    else:
        quiet = np.flatnonzero(~exc)
        quiet = quiet[quiet > 0]
        if quiet.size < 2:
            raise IdentificationError(f"{e.name}: one period and no non-excited DFT lines to estimate the noise from; "
                                      "record several periods")
        var = np.empty(k.size)
        for i, kk in enumerate(k):
            near = quiet[np.argsort(np.abs(quiet - kk), kind="stable")[:n_noise]]
            sy = np.mean(np.abs(Ym[near]) ** 2)
            su = np.mean(np.abs(Um[near]) ** 2)
            syu = np.mean(Ym[near] * np.conj(Um[near]))
            var[i] = max(float(sy + abs(H[i]) ** 2 * su - 2 * np.real(np.conj(H[i]) * syu)), 0.0) / pw[kk]
        notes.append(f"variance from the {n_noise} nearest non-excited lines (one period)")
        nav = np.ones(k.size, int)
    dist = distortion_lines(Y, k, fs, period)
    return FRFEstimate(e.name, "periodic", f[k], H, var, None, nav, (), tuple(notes), dist)


def _from_file(e: Experiment, coherence_min: float) -> FRFEstimate:
    fr = e.frf
    if fr.H.size and not np.any(np.abs(fr.H) > 0):
        raise IdentificationError(f"{e.name}: the FRF is zero at every line; check the columns (re, im) or the "
                                  "record, and the units")
    keep = np.ones(fr.freq_hz.size, bool)
    ex = []
    if fr.coherence is not None:
        low = fr.coherence < coherence_min
        ex = [{"freq_hz": float(x), "reason": f"low coherence {c:.2f} < {coherence_min:g}"}
              for x, c in zip(fr.freq_hz[low], fr.coherence[low])]
        keep = ~low
    zero = keep & (fr.H == 0)
    if zero.any():
        fz = fr.freq_hz[zero]
        raise IdentificationError(
            f"{e.name}: the FRF is 0+0j at {fz[0]:g} Hz" + (f" and {fz.size - 1} more line(s)" if fz.size > 1 else "")
            + ": an exact zero is a missing measurement, not a response (the fit weighs lines relative to |H|); "
            "remove those lines, or give them coherence 0 so that they are excluded")

    def pick(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.asarray(a)[keep]

    notes = () if fr.variance is not None else ("the FRF carries no variance: lines weighted relatively, "
                                                "intervals from the fit residual",)
    return FRFEstimate(e.name, "file", fr.freq_hz[keep], fr.H[keep], pick(fr.variance), pick(fr.coherence),
                       None, tuple(ex), notes)


def estimate_frf(experiment: Experiment, *, coherence_min: float = 0.5, nperseg: int | None = None,
                 max_lines: int = 400, max_blocks: int = MAX_BLOCKS, clip_run: int = 3, detect_clipping: bool = True,
                 min_input_db: float = -40.0, prefer_file_frf: bool = False,
                 period_samples: int | None = None) -> FRFEstimate:
    """Estimate the FRF of one experiment (module docstring for the methods).

    Parameters
    ----------
    experiment : Experiment
        Time series (stepped sine with its step windows, or chirp/multisine/noise), or an FRF.
    coherence_min : float
        H1 (and file) lines with coherence below this are excluded.
    nperseg : int, optional
        Welch segment length [samples]; default the largest power of 2 <= N/8 (>= 15 segments).
    max_lines : int
        H1: at most this many (log-spaced) lines are kept.
    max_blocks : int
        Stepped sine: at most this many blocks (repeated whole periods) per step.
    clip_run : int
        Samples an extreme value must be held to count as a rail (clipping).
    detect_clipping : bool
    min_input_db : float
        H1: lines whose input power is below its peak by more than this [dB] are not excited.
    prefer_file_frf : bool
        Use the group's stored FRF even when time series are present.
    period_samples : int, optional
        Period of a periodic (multisine, periodic sweep) excitation [samples]: use the periodic
        DFT estimator instead of H1. Default: the experiment's own ``period_samples`` (with its
        designed ``excited_bins``), if it carries one.

    An experiment with a ``reference`` (a closed-loop record) is estimated by
    :func:`dualdob.sysid.closedloop.indirect_frf` (``S_yr / S_ur``) instead of H1 or the periodic
    estimator; a stepped sine keeps its sine correlation, which the noise does not bias.

    Raises
    ------
    IdentificationError
        Nothing usable (all segments clipped, record too short, no input power).
    """
    e = experiment
    if e.output is None and e.input is not None and e.frf is None:
        raise IdentificationError.on(None, f"{e.name}: holds the designed excitation only (a skeleton written by dualdob "
                                     "excite); put the measured response in dataset output (and the measured input in "
                                     "input), or play it on the simulated platform: "
                                     "dualdob simulate sweep {simulate.sweep.excitation} FILE")
    if e.input is None or e.output is None or (prefer_file_frf and e.frf is not None):
        if e.frf is None:
            raise IdentificationError(f"{e.name}: neither time series nor an FRF to estimate from")
        return _from_file(e, coherence_min)
    if e.fs_hz is None:
        raise IdentificationError.on(None, f"{e.name}: missing sampling rate fs; pass {{fs_hz}} (Hz)")
    if e.input.size != e.output.size:
        raise IdentificationError(f"{e.name}: input has {e.input.size} samples but output has {e.output.size}")
    if not (np.all(np.isfinite(e.input)) and np.all(np.isfinite(e.output))):
        raise IdentificationError(f"{e.name}: NaN or Inf samples in the time series; remove or repair them")
    for what, x, opt in (("input", e.input, "{input_col}, {var} input or {record}"),
                         ("output", e.output, "{output_col}, {var} output or {record}")):
        if x.size and np.ptp(x) == 0:
            raise IdentificationError.on(None, f"{e.name}: the {what} is constant ({x[0]:g} in every sample): nothing to "
                                         f"estimate a response from; check which signal is the {what} ({opt})")
    if e.excitation == "stepped-sine":
        if e.step_freq is None or e.step_start is None or e.step_stop is None:
            raise IdentificationError(f"{e.name}: stepped-sine data without step_freq/step_start/step_stop")
        return _stepped_sine(e, max_blocks, clip_run, detect_clipping)
    if e.reference is not None:
        return indirect_frf(e, nperseg=nperseg, period_samples=period_samples, coherence_min=coherence_min,
                            min_input_db=min_input_db, max_lines=max_lines)
    bins = None
    if e.period_samples is not None and (period_samples is None or int(period_samples) == e.period_samples):
        period_samples, bins = e.period_samples, e.excited_bins
    if period_samples is not None:
        if int(period_samples) < 4:
            raise IdentificationError(f"{e.name}: period of {period_samples} samples is too short")
        return _periodic(e, int(period_samples), min_input_db, bins=bins)
    return _h1(e, nperseg, coherence_min, max_lines, clip_run, detect_clipping, min_input_db)
