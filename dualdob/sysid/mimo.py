"""MIMO FRF of a square system from several experiments: ``H = Y U^-1`` per line, then one channel.

An ``n x n`` system (``n`` actuators, ``n`` sensors) is excited in one or more experiments, each
recording all ``n`` inputs and ``n`` outputs. Every record is cut into snapshots (whole periods
of a periodic excitation, unwindowed; otherwise Hann segments of
:func:`~dualdob.sysid.frfrecord.default_nperseg` samples with 50 % overlap), each giving per line the
input vector ``u_s`` and the output vector ``y_s`` (DFT coefficients). Stacking the snapshots
of every experiment as columns of ``U`` (``n x S``) and ``Y``, the least-squares estimate per line
is

    ``H = Y U^H (U U^H)^-1``

(``Y U^-1`` when ``S = n``; the MIMO H1 estimate when the snapshots are segments). It exists
only when the experiments excite ``n`` independent input directions at that line: the
condition number of ``U`` (ratio of its largest to smallest singular value) says how well; the
noise of ``H`` grows as its square, so past :data:`COND_MAX` (100) the estimate is refused,
naming the line and the number.

Variance: the snapshots satisfy ``y_s = H u_s + e_s``, a linear regression per output row, so
``var(H_ij) = sigma_i^2 [(U U^H)^-1]_jj`` with ``sigma_i^2 = sum_s |e_is|^2 / (S - n)`` (times
:data:`~dualdob.sysid.frfrecord.H1_OVERLAP_FACTOR` for overlapped Hann segments, whose noise is
correlated). With ``S = n`` nothing is left to estimate the noise from: the variance is unknown.

Examples
--------
>>> rng = np.random.default_rng(0)
>>> H0 = np.array([[1.0, 0.5], [-0.2, 2.0]])
>>> u = [rng.standard_normal((4096, 2)) for _ in range(2)]
>>> recs = [MimoRecord(1000.0, x, x @ H0.T, f"exp{i}") for i, x in enumerate(u)]
>>> M = mimo_frf(recs)
>>> bool(np.allclose(M.H[10], H0))
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import IdentificationError
from .frfrecord import H1_OVERLAP_FACTOR, FRFEstimate, default_nperseg, log_thin

__all__ = ["MimoRecord", "MimoFRF", "mimo_frf", "mimo_channel", "COND_MAX"]

#: Largest condition number of the stacked input spectra ``U`` accepted on a line.
COND_MAX = 100.0


@dataclass(frozen=True)
class MimoRecord:
    """One experiment of a square MIMO system.

    Attributes
    ----------
    fs_hz : float
        Sample rate [Hz].
    inputs, outputs : ndarray, shape (N, n)
        The ``n`` input and ``n`` output channels, one column each.
    source : str
    """

    fs_hz: float
    inputs: np.ndarray
    outputs: np.ndarray
    source: str = ""


@dataclass(frozen=True)
class MimoFRF:
    """Per-line MIMO estimate.

    Attributes
    ----------
    freq_hz : ndarray, shape (L,)
    H : ndarray, shape (L, n, n)
        ``H[l, i, j]``: output ``i`` per input ``j``.
    variance : ndarray, shape (L, n, n) or None
    cond : ndarray, shape (L,)
        Condition number of ``U`` per line.
    n_snapshots : int
    notes : tuple of str
    """

    freq_hz: np.ndarray
    H: np.ndarray
    variance: np.ndarray | None
    cond: np.ndarray
    n_snapshots: int
    notes: tuple[str, ...]


def _snapshots(r: MimoRecord, period: int | None, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """DFT snapshots ``(S, n, bins)`` of the inputs and outputs of one record."""
    def cut(x: np.ndarray) -> np.ndarray:
        N = x.shape[0]
        if period is not None:
            P = N // period
            seg = x[:P * period].reshape(P, period, x.shape[1])
            return np.fft.rfft(seg, axis=1).transpose(0, 2, 1)
        step = nperseg // 2
        seg = np.lib.stride_tricks.sliding_window_view(x, nperseg, axis=0)[::step]     # (S, n, nperseg)
        win = np.hanning(nperseg + 1)[:-1]
        return np.fft.rfft((seg - seg.mean(axis=2, keepdims=True)) * win, axis=2)
    return cut(r.inputs), cut(r.outputs)


def mimo_frf(records: Sequence[MimoRecord], *, period_samples: int | None = None, nperseg: int | None = None,
             min_input_db: float = -40.0, cond_max: float = COND_MAX, max_lines: int = 400) -> MimoFRF:
    """``H = Y U^H (U U^H)^-1`` per line from the records' snapshots (module docstring).

    Parameters
    ----------
    records : sequence of MimoRecord
        Experiments at the same rate, each with ``n`` inputs and ``n`` outputs.
    period_samples : int, optional
        Period of a periodic excitation [samples]: snapshots are whole periods.
    nperseg : int, optional
        Welch segment length otherwise (default :func:`~dualdob.sysid.frfrecord.default_nperseg` of
        the shortest record).
    min_input_db : float
        Lines whose summed input power is more than this below its peak [dB] are not excited.
    cond_max : float
        Largest condition number of ``U`` accepted on an excited line.
    max_lines : int
        At most this many (log-spaced) lines are kept.

    Raises
    ------
    IdentificationError
        Records of different rates or shapes, a system that is not square, too few snapshots,
        or experiments that are not independent (condition number of ``U`` past ``cond_max``).
    """
    if not records:
        raise IdentificationError.on("mimo", "no experiment given")
    n = records[0].inputs.shape[1]
    fs = records[0].fs_hz
    for r in records:
        if r.inputs.ndim != 2 or r.outputs.ndim != 2 or r.inputs.shape[1] != r.outputs.shape[1]:
            raise IdentificationError.on("mimo", f"{r.source}: {r.inputs.shape[-1]} input and {r.outputs.shape[-1]} output "
                                                  "channels; a square system has as many of each ({input_col}/{output_col})")
        if r.inputs.shape[1] != n or r.fs_hz != fs:
            raise IdentificationError.on("mimo", f"{r.source}: every experiment must have the same channels and sample rate "
                                         f"({n} channels at {fs:g} Hz in the first)")
        if r.inputs.shape[0] != r.outputs.shape[0]:
            raise IdentificationError.on("mimo", f"{r.source}: inputs and outputs have different lengths")
    if n < 2:
        raise IdentificationError.on("mimo", "one input channel; a MIMO estimate needs at least two (or drop {mimo})")
    Nmin = min(r.inputs.shape[0] for r in records)
    if period_samples is not None:
        if Nmin < period_samples:
            raise IdentificationError.on("mimo", f"a record of {Nmin} samples is shorter than one period ({period_samples})")
        seglen, hann = int(period_samples), False
    else:
        seglen, hann = int(nperseg or default_nperseg(Nmin)), True
        if seglen > Nmin:
            raise IdentificationError.on("mimo", f"a record of {Nmin} samples is shorter than one segment ({seglen})")
    U_parts, Y_parts = zip(*(_snapshots(r, period_samples, seglen) for r in records))
    U = np.concatenate(U_parts, axis=0)           # (S, n, bins)
    Y = np.concatenate(Y_parts, axis=0)
    S = U.shape[0]
    if S < n:
        raise IdentificationError.on("mimo", f"{S} snapshot(s) (experiments x periods or segments) for {n} inputs; "
                                     f"give at least {n} experiments (one per input direction) or longer records")
    f = np.fft.rfftfreq(seglen, 1 / fs)
    pw = np.sum(np.abs(U) ** 2, axis=(0, 1))
    pw[0] = 0.0
    exc = (pw >= pw.max() * 10 ** (min_input_db / 10)) & (np.arange(f.size) >= 1)
    if not exc.any() or pw.max() == 0:
        raise IdentificationError.on("mimo", "the inputs carry no power; check {input_col}")
    idx = np.flatnonzero(exc)
    Ul = U[:, :, idx].transpose(2, 1, 0)          # (L, n, S)
    Yl = Y[:, :, idx].transpose(2, 1, 0)
    sv = np.linalg.svd(Ul, compute_uv=False)
    with np.errstate(divide="ignore"):
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / np.maximum(sv[:, -1], 1e-300), np.inf)
    bad = cond > cond_max
    if bad.any():
        k = int(np.argmax(cond))
        raise IdentificationError.on(
            "mimo", f"the experiments are not independent: condition number of U {cond[k]:.3g} (> {cond_max:g}) at "
            f"{f[idx][k]:.4g} Hz, {int(bad.sum())} of {idx.size} lines past it; excite another input direction in each "
            f"experiment (orthogonal multisines, one actuator at a time) and give at least {n} of them")
    UUh = Ul @ np.conj(Ul.transpose(0, 2, 1))
    inv = np.linalg.inv(UUh)
    H = Yl @ np.conj(Ul.transpose(0, 2, 1)) @ inv
    var = None
    if S > n:
        E = Yl - H @ Ul
        sig2 = np.sum(np.abs(E) ** 2, axis=2) / (S - n)          # (L, n)
        var = sig2[:, :, None] * np.real(np.diagonal(inv, axis1=1, axis2=2))[:, None, :]
        if hann:
            var = var * H1_OVERLAP_FACTOR
    fl = f[idx]
    notes = [f"MIMO {n}x{n}: H = Y U^H (U U^H)^-1 per line over {S} snapshots of {len(records)} experiment(s) "
             f"({'whole periods' if not hann else 'Hann segments'} of {seglen} samples); condition number of U "
             f"{cond.min():.3g}-{cond.max():.3g}"]
    if fl.size > max_lines:
        pick = log_thin(fl, max_lines)
        notes.append(f"{fl.size} lines thinned to {pick.size} log-spaced lines")
        fl, H, cond = fl[pick], H[pick], cond[pick]
        var = None if var is None else var[pick]
    return MimoFRF(fl, H, var, cond, S, tuple(notes))


def mimo_channel(M: MimoFRF, out: int, inp: int, experiment: str) -> FRFEstimate:
    """The FRF of output ``out`` per input ``inp`` (0-based) as an :class:`FRFEstimate` of ``experiment``.

    Raises
    ------
    IdentificationError
        A channel outside the system.
    """
    n = M.H.shape[1]
    if not (0 <= out < n and 0 <= inp < n):
        raise IdentificationError.on(None, f"{{channel}} {out},{inp}: out of range; the system is {n}x{n} (channels 0-{n - 1})")
    var = None if M.variance is None else M.variance[:, out, inp]
    # n_averages carries the residual's degrees of freedom (S - n) as K - 1, as fit.select_lines reads it
    note = f"channel output {out} / input {inp} of the MIMO estimate"
    info: Any = (note,)
    return FRFEstimate(experiment, "mimo", M.freq_hz, M.H[:, out, inp], var, None,
                       np.full(M.freq_hz.size, M.n_snapshots - n + 1), (), tuple(M.notes) + info)
