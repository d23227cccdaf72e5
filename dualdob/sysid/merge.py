r"""One model from several experiments (MATLAB ``merge`` of ``idfrd`` data), each with its own variance.

The lines of all experiments are pooled and fitted together by weighted least squares; line
``k`` of experiment ``i`` is weighted by ``1 / v_{ik}``, the variance that experiment's own
data give (stepped-sine block spread, H1 coherence, period spread). An experiment whose FRF
carries no variance (an FRF table or UFF record without one) is fitted alone first with
relative weights, and its lines get ``v_k = s_i^2 |H_k|^2`` with ``s_i^2 = chi2_i/dof_i`` of that
fit: its own noise level, so a noisy rig does not count as much as a quiet one. After the joint
fit, :func:`merge_report` gives each experiment's chi2/dof against the merged model (an
experiment far above the others disagrees with them: another plant state or set-up).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable, Sequence

import numpy as np

from dualdob.discretize import zoh_frequency_response
from dualdob.modelfile import FittedModel

from .fit import clean_json, velocity_to_position
from .frf import FRFEstimate

__all__ = ["merge_frfs", "merge_report"]


def merge_frfs(parts: Sequence[tuple[str, FRFEstimate]],
               fit_alone: Callable[[FRFEstimate], FittedModel]
               ) -> tuple[FRFEstimate, list[FRFEstimate], list[dict[str, Any]]]:
    """Pool the FRF estimates ``parts`` (``(source, estimate)``) of one experiment.

    Parameters
    ----------
    parts : sequence of (str, FRFEstimate)
    fit_alone : callable
        Fits one estimate alone (used for the experiments without variances).

    Returns
    -------
    (FRFEstimate, list of FRFEstimate, list of dict)
        The pooled estimate (lines sorted by frequency, ``method`` the common method or
        ``"merged"``), each part with the variance it was pooled with, and per experiment its
        source, lines and where its variance comes from.
    """

    f, H, v, coh, nav, ex, info, with_var = [], [], [], [], [], [], [], []
    for src, E in parts:
        if E.variance is not None:
            var = np.asarray(E.variance, float)
            origin = "per line, from the data"
            k = E.n_averages if E.n_averages is not None else np.zeros(E.freq_hz.size, int)
        else:
            m = fit_alone(E)
            s2 = float(m.quality["chi2"]) / float(m.quality["dof"])
            # the relative weights of that fit were |H|^2 (select_lines); s2 scales them to variances
            var = s2 * np.abs(np.asarray(E.H)) ** 2
            origin = f"estimated from its own fit: relative sd {np.sqrt(s2):.3g} per line"
            k = np.zeros(E.freq_hz.size, int)
        with_var.append(replace(E, variance=var))
        f.append(np.asarray(E.freq_hz, float))
        H.append(np.asarray(E.H, complex))
        v.append(var)
        coh.append(np.full(E.freq_hz.size, np.nan) if E.coherence is None else np.asarray(E.coherence, float))
        nav.append(np.asarray(k))
        ex += [{**x, "source": src} for x in E.excluded]
        info.append({"source": src, "method": E.method, "n_lines": int(E.freq_hz.size), "variance": origin,
                     "band_hz": [float(E.freq_hz[0]), float(E.freq_hz[-1])] if E.freq_hz.size else None})
    fa, Ha, va, ca, na = (np.concatenate(x) for x in (f, H, v, coh, nav))
    o = np.argsort(fa, kind="stable")
    methods = {E.method for _, E in parts}
    # the (K-1)/(K-3) weight correction of select_lines needs every line's K; a line without one
    # (variance from a fit) is passed as K = 0, which it leaves unscaled
    nav_out = na[o] if np.all(na > 0) else None
    est = FRFEstimate(parts[0][1].experiment, methods.pop() if len(methods) == 1 else "merged", fa[o], Ha[o], va[o],
                      None if np.all(np.isnan(ca)) else np.nan_to_num(ca[o], nan=1.0), nav_out, tuple(ex),
                      (f"{len(parts)} experiments merged: {', '.join(s for s, _ in parts)}",))
    return est, with_var, info


def merge_report(name: str, m: FittedModel, parts: Sequence[FRFEstimate],
                 info: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each experiment's chi2 per line against the merged fit ``m`` (with the pooled variances ``parts``)."""
    out = []
    for E, inf in zip(parts, info):
        fr = (velocity_to_position(E) if name == "Gp" else E).to_frfdata()
        f = np.asarray(fr.freq_hz, float)
        w = 2 * np.pi * f
        G = m.tf.freqresp(w) * np.exp(-1j * w * m.delay_s)
        if m.quality.get("sampling_hz"):
            G = zoh_frequency_response(m.tf, w, float(m.quality["sampling_hz"]))
        v = np.asarray(fr.variance, float)
        lo, hi = m.quality.get("fit_band_hz", [f[0], f[-1]])
        inb = (f >= lo) & (f <= hi)
        chi = np.abs(fr.H[inb] - G[inb]) ** 2 / v[inb]
        out.append({**inf, "n_lines_in_band": int(inb.sum()),
                    "chi2_per_line": float(np.mean(chi)) if chi.size else None})
    return clean_json(out)
