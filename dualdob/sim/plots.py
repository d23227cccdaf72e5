"""Time-domain error figure of ``dualdob verify --plot`` (the paper's Fig. 11 style)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dualdob.plotting import STRUCTURE_COLORS as _COLORS
from dualdob.plotting import new_figure, save_figure

__all__ = ["STRUCTURE_LABELS", "errors_figure", "plot_errors"]

STRUCTURE_LABELS = {"no_dob": "NO-DOB", "acc_dob": "ACC-DOB", "dual_dob": "Dual-DOB"}


def errors_figure(res: Any) -> Any:
    """A matplotlib figure of the error traces of a :class:`~dualdob.sim.VerifyResult` run with
    ``keep_traces=True``: one panel per disturbance frequency, errors in urad."""
    n = len(res.rows)
    fig, axes = new_figure(n, 1, figsize=(8.0, 2.2 * n + 0.6))
    for ax, row in zip(axes[:, 0], res.rows):
        for st, (t, th) in res.traces[row.freq_hz].items():
            ax.plot(t, th * 1e6, color=_COLORS[st], lw=0.8,
                    label=f"{STRUCTURE_LABELS[st]} (rms {row.rms[st] * 1e6:.3g} urad)")
        ax.set_ylabel("error [urad]")
        ax.set_title(f"base disturbance {row.freq_hz:g} Hz", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def plot_errors(path: str | Path, res: Any) -> None:
    """Write :func:`errors_figure` to ``path`` atomically."""
    save_figure(errors_figure(res), path)
