"""The rejection figure of ``tune --plot``, ``analyze --plot``, ``demo`` and the report.

One drawing for every command, so that a design looks the same wherever it is shown: the
structure sets the colour (NO-DOB black, ACC-DOB blue, Dual-DOB red) and the design's role its
line style (tuned solid, paper dashed); ``|1 - Ga~ Cfa|`` is one curve per design in the role's
colour (:data:`dualdob.plotting.DESIGN_STYLES`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dualdob.platform import Design, Platform
from dualdob.plotting import STRUCTURE_COLORS, design_style, new_figure, save_figure

__all__ = ["ShownDesign", "figure_grid_hz", "shown_designs", "draw_rejection", "draw_acc_dob", "rejection_figure",
           "plot_rejection"]


@dataclass(frozen=True)
class ShownDesign:
    """A design as drawn: its role (``"tuned"`` or ``"paper"``: the style) and its legend label."""

    role: str
    label: str
    design: Design


def figure_grid_hz(platform: Platform, n: int = 600) -> np.ndarray:
    """Frequencies of the rejection figures [Hz]: 0.1 Hz to 0.9 x the fast Nyquist frequency (at most 500 Hz)."""
    return np.geomspace(0.1, min(500.0, platform.rates.fast_hz / 2 * 0.9), n)


def shown_designs(platform: Platform, design: Design | None, *, with_paper: bool = True) -> list[ShownDesign]:
    """``design`` (role ``tuned`` unless it is the platform's paper design) and, when the platform
    has one and ``with_paper``, the paper's design: the tuned one first, the paper's after it."""
    out = []
    if design is not None:
        role = "paper" if design.name == "paper" else "tuned"
        out.append(ShownDesign(role, "paper" if role == "paper" else (design.name or "tuned"), design))
    if with_paper and "paper" in platform.designs and not any(s.role == "paper" for s in out):
        out.append(ShownDesign("paper", "paper", platform.design("paper")))
    return out


def _responses(platform: Platform, shown: Sequence[ShownDesign], f_hz: np.ndarray) -> tuple[np.ndarray, list]:
    from dualdob.tuning.loops import LoopBlocks, hz_to_rad, loop_response

    w = hz_to_rad(f_hz)
    e0 = loop_response(LoopBlocks.from_platform(platform, None), w).E0
    return e0, [(s, loop_response(LoopBlocks.from_platform(platform, s.design), w)) for s in shown]


def _db(x: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.abs(x))


def draw_rejection(ax: Any, f_hz: np.ndarray, e0: np.ndarray, resp: Sequence[tuple[ShownDesign, Any]], *,
                   band_hz: tuple[float, float] | None = None, title: str = "") -> None:
    """``|E_0|``, ``|E_acc|``, ``|E_dual|`` [dB] on ``ax`` (structure colours, design line styles)."""
    ax.semilogx(f_hz, _db(e0), color=STRUCTURE_COLORS["no_dob"], label="three loops (NO-DOB)")
    for s, r in resp:
        ls = design_style(s.role)["ls"]
        ax.semilogx(f_hz, _db(r.Eacc), color=STRUCTURE_COLORS["acc_dob"], ls=ls, label=f"ACC-DOB ({s.label})")
        ax.semilogx(f_hz, _db(r.Edual), color=STRUCTURE_COLORS["dual_dob"], ls=ls, label=f"Dual-DOB ({s.label})")
    if band_hz is not None:
        ax.axvspan(band_hz[0], band_hz[1], color="0.92", zorder=0, label="design band")
    ax.set_ylabel("|theta / theta_d| [dB]")
    ax.set_title(title or "Disturbance rejection (Fig. 12 style)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")


def draw_acc_dob(ax: Any, f_hz: np.ndarray, resp: Sequence[tuple[ShownDesign, Any]], *,
                 band_hz: tuple[float, float] | None = None) -> None:
    """``|1 - Ga~ Cfa|`` [dB] on ``ax``, one curve per design in its role's colour and style."""
    for s, r in resp:
        ax.semilogx(f_hz, _db(r.Da), label=s.label, **design_style(s.role))
    ax.axhline(0.0, color="k", lw=0.8, ls=":")
    if band_hz is not None:
        ax.axvspan(band_hz[0], band_hz[1], color="0.92", zorder=0)
    ax.set_ylabel("|1 - Ga~ Cfa| [dB]")
    ax.set_xlabel("frequency [Hz]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")


def rejection_figure(platform: Platform, shown: Sequence[ShownDesign], *, band_hz: tuple[float, float] | None = None,
                     title: str = "", f_hz: np.ndarray | None = None) -> Any:
    """The two-panel figure: rejection curves above ``|1 - Ga~ Cfa|``.

    Parameters
    ----------
    platform : Platform
        True plant, controllers and delays.
    shown : sequence of ShownDesign
        Designs to draw (:func:`shown_designs`).
    band_hz : (low, high), optional
        Shaded design band [Hz].
    title : str
    f_hz : ndarray, optional
        Frequencies [Hz] (default :func:`figure_grid_hz`).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> fig = rejection_figure(p, shown_designs(p, p.design("paper")), band_hz=(1.0, 20.0))
    >>> [len(a.lines) for a in fig.axes]            # NO-DOB, ACC-DOB, Dual-DOB; one |1 - Ga~ Cfa| + the 0 dB line
    [3, 2]
    """
    f = figure_grid_hz(platform) if f_hz is None else np.asarray(f_hz, dtype=float)
    e0, resp = _responses(platform, shown, f)
    fig, ax = new_figure(2, 1, figsize=(8.0, 7.0))
    draw_rejection(ax[0, 0], f, e0, resp, band_hz=band_hz, title=title)
    draw_acc_dob(ax[1, 0], f, resp, band_hz=band_hz)
    return fig


def plot_rejection(path: str | Path, platform: Platform, shown: Sequence[ShownDesign], *,
                   band_hz: tuple[float, float] | None = None, title: str = "") -> None:
    """Write :func:`rejection_figure` to ``path`` (atomically; format from the suffix)."""
    save_figure(rejection_figure(platform, shown, band_hz=band_hz, title=title), path)
