"""FRF of a plant measured with its loop closed: the indirect ("3-point") estimate ``G = S_yr / S_ur``.

In a closed loop the plant input ``u`` is correlated with the output noise (the controller feeds
the noise back), so H1 ``S_uy/S_uu`` is biased: where the noise dominates the reference it tends
to ``-1/C`` (the controller's inverse), not to ``G``. The reference ``r`` (the excitation added in
the loop, recorded alongside) is uncorrelated with the noise; with ``u = T_ur r + ...`` and
``y = T_yr r + ...``, ``G = T_yr / T_ur``, estimated per line as

    ``G = S_yr / S_ur = sum_s conj(R_s) Y_s / sum_s conj(R_s) U_s``

over snapshots ``s`` (Hann segments, 50 % overlap, or whole periods of a periodic excitation).
This is an instrumental-variable estimate with the reference as instrument: its residual
``v_s = Y_s - G U_s`` is what the output noise leaves, and to first order

    ``var(G) = [sum_s |v_s|^2 / (S - 1)] sum_s |R_s|^2 / |sum_s conj(R_s) U_s|^2``

(times :data:`~dualdob.sysid.frfrecord.H1_OVERLAP_FACTOR` for overlapped Hann segments). Lines where
the reference carries no power, or explains little of ``u`` (coherence of ``r`` and ``u`` below
``coherence_min``), are excluded with the reason.

Examples
--------
>>> rng = np.random.default_rng(1)
>>> r = rng.standard_normal(1 << 15)
>>> e = Experiment("acceleration", 1000.0, "noise", input=r, output=2 * r, reference=r)
>>> E = indirect_frf(e)
>>> bool(np.allclose(E.H, 2.0))
True
"""

from __future__ import annotations

import numpy as np

from dualdob.sweepfile import Experiment

from .errors import IdentificationError
from .frfrecord import H1_OVERLAP_FACTOR, FRFEstimate, default_nperseg, log_thin

__all__ = ["indirect_frf", "check_reference"]


def check_reference(e: Experiment) -> np.ndarray:
    """The experiment's reference, checked: same length as the input, finite, not constant.

    Raises
    ------
    IdentificationError
        A reference of zeros (or any constant), of the wrong length or with NaN/Inf.
    """
    r = np.asarray(e.reference, float)
    src = "{reference_col} or the sweep file's reference dataset"
    if r.shape != np.shape(e.input):
        raise IdentificationError.on(None, f"{e.name}: the reference has {r.size} samples but the input {np.size(e.input)}; "
                                     f"check {src}")
    if not np.all(np.isfinite(r)):
        raise IdentificationError(f"{e.name}: NaN or Inf samples in the reference; repair them or drop the reference")
    if r.size == 0 or np.ptp(r) == 0:
        what = "zero" if r.size and r[0] == 0 else f"constant ({r[0]:g})" if r.size else "empty"
        raise IdentificationError.on(None, f"{e.name}: the reference channel is {what} in every sample: it cannot stand in for "
                                     f"the excitation; name the recorded excitation ({src}), or drop it for an open-loop record")
    return r


def indirect_frf(e: Experiment, *, nperseg: int | None = None, period_samples: int | None = None,
                 coherence_min: float = 0.5, min_input_db: float = -40.0, max_lines: int = 400) -> FRFEstimate:
    """``G = S_yr / S_ur`` per line (module docstring).

    Parameters
    ----------
    e : Experiment
        Time series with ``reference``.
    nperseg : int, optional
        Welch segment length [samples] (default :func:`~dualdob.sysid.frfrecord.default_nperseg`).
    period_samples : int, optional
        Period of a periodic reference: snapshots are whole periods, unwindowed.
    coherence_min : float
        Lines where the coherence of reference and input is lower are excluded.
    min_input_db : float
        Lines where the reference's power is more than this below its peak [dB] are not excited.
    max_lines : int
        At most this many (log-spaced) lines are kept.

    Raises
    ------
    IdentificationError
        A reference of zeros, too short a record, or no line the reference excites.
    """
    r = check_reference(e)
    u, y = np.asarray(e.input, float), np.asarray(e.output, float)
    fs = float(e.fs_hz)
    N = u.size
    if period_samples is not None:
        L, hann = int(period_samples), False
        P = N // L
        if P < 2:
            raise IdentificationError(f"{e.name}: the indirect estimate needs at least 2 periods of {L} samples; "
                                      f"the record holds {N / L:.2f}")
        R, U, Y = (np.fft.rfft(x[:P * L].reshape(P, L), axis=1) for x in (r, u, y))
    else:
        L, hann = int(nperseg or default_nperseg(N)), True
        if L > N:
            raise IdentificationError(f"{e.name}: record of {N} samples is shorter than one Welch segment ({L})")
        win = np.hanning(L + 1)[:-1]

        def seg(x: np.ndarray) -> np.ndarray:
            s = np.lib.stride_tricks.sliding_window_view(x, L)[::L // 2]
            return np.fft.rfft((s - s.mean(axis=1, keepdims=True)) * win, axis=1)
        R, U, Y = seg(r), seg(u), seg(y)
    S = R.shape[0]
    if S < 4:
        raise IdentificationError(f"{e.name}: only {S} snapshots for the indirect estimate; it needs at least 4: "
                                  "record longer or use shorter segments")
    f = np.fft.rfftfreq(L, 1 / fs)
    Srr = np.sum(np.abs(R) ** 2, axis=0)
    Suu = np.sum(np.abs(U) ** 2, axis=0)
    Sur = np.sum(np.conj(R) * U, axis=0)
    Syr = np.sum(np.conj(R) * Y, axis=0)
    pw = Srr.copy()
    pw[0] = 0.0
    exc = (pw >= pw.max() * 10 ** (min_input_db / 10)) & (np.arange(f.size) >= (2 if hann else 1)) & (np.abs(Sur) > 0)
    if not exc.any():
        raise IdentificationError(f"{e.name}: the reference excites no line; check the reference channel")
    idx = np.flatnonzero(exc)
    G = Syr[idx] / Sur[idx]
    coh = np.clip(np.abs(Sur[idx]) ** 2 / (Srr[idx] * Suu[idx]), 0.0, 1.0)
    v = Y[:, idx] - G * U[:, idx]
    var = np.sum(np.abs(v) ** 2, axis=0) / (S - 1) * Srr[idx] / np.abs(Sur[idx]) ** 2
    if hann:
        var = var * H1_OVERLAP_FACTOR
    low = coh < coherence_min
    ex = tuple({"freq_hz": float(f[i]), "reason": f"reference explains little of the input (coherence r-u {c:.2f} < "
                f"{coherence_min:g})"} for i, c in zip(idx[low], coh[low]))
    keep = ~low
    fl, G, var, coh = f[idx][keep], G[keep], var[keep], coh[keep]
    notes = [f"closed loop: indirect estimate G = S_yr/S_ur over {S} {'Hann segments' if hann else 'periods'} of {L} "
             f"samples ({fs / L:.4g} Hz resolution); coherence column is that of reference and input"]
    if fl.size > max_lines:
        pick = log_thin(fl, max_lines)
        notes.append(f"{fl.size} lines thinned to {pick.size} log-spaced lines")
        fl, G, var, coh = fl[pick], G[pick], var[pick], coh[pick]
    if fl.size == 0:
        raise IdentificationError.on(None, f"{e.name}: the reference explains too little of the input at every line "
                                            f"(coherence r-u < {coherence_min:g}); raise the excitation or lower {{coherence_min}}")
    return FRFEstimate(e.name, "indirect", fl, G, var, coh, np.full(fl.size, S), ex, tuple(notes))
