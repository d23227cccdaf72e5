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

from dualdob.loops.algebra import LoopBlocks, hz_to_rad, loop_response
from dualdob.platform import Design, Platform
from dualdob.plotting import CONTRIBUTION_COLORS, LIMIT_COLOR, STRUCTURE_COLORS, design_style, new_figure, save_figure

__all__ = ["ShownDesign", "figure_grid_hz", "shown_designs", "draw_rejection", "draw_acc_dob", "rejection_figure",
           "plot_rejection", "fallback_grid_hz", "fallback_figure", "Budget", "budget_segments", "jitter_figure"]


@dataclass(frozen=True)
class ShownDesign:
    """A design as drawn: its role (``"tuned"`` or ``"paper"``: the style) and its legend label."""

    role: str
    label: str
    design: Design


def figure_grid_hz(platform: Platform, n: int = 600) -> np.ndarray:
    """Frequencies of the rejection figures [Hz]: 0.1 Hz to 0.9 x the fast Nyquist frequency (at most 500 Hz)."""
    return np.geomspace(0.1, min(500.0, platform.rates.nyquist_hz * 0.9), n)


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


def design_responses(platform: Platform, shown: Sequence[ShownDesign], f_hz: np.ndarray) -> tuple[np.ndarray, list]:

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
    e0, resp = design_responses(platform, shown, f)
    fig, ax = new_figure(2, 1, figsize=(8.0, 7.0))
    draw_rejection(ax[0, 0], f, e0, resp, band_hz=band_hz, title=title)
    draw_acc_dob(ax[1, 0], f, resp, band_hz=band_hz)
    return fig


def plot_rejection(path: str | Path, platform: Platform, shown: Sequence[ShownDesign], *,
                   band_hz: tuple[float, float] | None = None, title: str = "") -> None:
    """Write :func:`rejection_figure` to ``path`` (atomically; format from the suffix)."""
    save_figure(rejection_figure(platform, shown, band_hz=band_hz, title=title), path)


# ------------------------------------------------------------------------------------ fallback modes
def fallback_grid_hz(platform: Platform, band_hz: tuple[float, float], n: int = 600) -> np.ndarray:
    """The band and a decade either side of it [Hz] (at most 0.9 x the fast Nyquist frequency),
    with the band's edges on the grid (a design's worst in-band point may sit on an edge)."""
    hi = min(band_hz[1] * 10.0, platform.rates.nyquist_hz * 0.9)
    f = np.geomspace(band_hz[0] / 10.0, hi, n)
    return np.unique(np.concatenate([f, [b for b in band_hz if f[0] <= b <= f[-1]]]))


def fallback_figure(platform: Platform, shown: Sequence[ShownDesign], band_hz: tuple[float, float], *,
                    limit_db: float | None = None, f_hz: np.ndarray | None = None) -> Any:
    """ACC-DOB alone (``Cfp = 0``): ``20 log10 |E_acc / E_0|`` [dB] of each design.

    The fallback when the position observer is switched off (CCD lost): above 0 dB the
    acceleration observer alone does worse than the three loops; the tuner bounds it in band by
    ``limit_db`` (``--acc-only-excess-db``). One curve per design in its role's colour and style
    (the exact loop algebra, :func:`dualdob.loops.algebra.loop_response`), 0 dB dotted, the limit
    over the band in :data:`dualdob.plotting.LIMIT_COLOR`, the band shaded, each design's worst
    in-band point marked and labelled.

    Parameters
    ----------
    platform : Platform
    shown : sequence of ShownDesign
    band_hz : (low, high)
        Design band [Hz]; the figure spans a decade either side (:func:`fallback_grid_hz`).
    limit_db : float, optional
        The goal's limit [dB] (None or inf: not drawn).
    f_hz : ndarray, optional

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> fig = fallback_figure(p, shown_designs(p, p.design("paper")), (1.0, 20.0), limit_db=3.0)
    >>> [ln.get_label() for ln in fig.axes[0].get_lines()]
    ['paper', '0 dB (three loops)', 'limit +3 dB']
    """
    f = fallback_grid_hz(platform, band_hz) if f_hz is None else np.asarray(f_hz, dtype=float)
    e0, resp = design_responses(platform, shown, f)
    fig, ax = new_figure(1, 1, figsize=(8.0, 4.2))
    a = ax[0, 0]
    inband = (f >= band_hz[0]) & (f <= band_hz[1])
    top = 0.0
    for s, r in resp:
        y = _db(r.Eacc / e0)
        st = design_style(s.role)
        a.semilogx(f, y, label=s.label, **st)
        if inband.any():      # the worst in-band point, the figure the goal bounds
            i = np.flatnonzero(inband)[np.argmax(y[inband])]
            a.scatter([f[i]], [y[i]], color=st["color"], s=28, zorder=5,
                      label=f"{s.label}: worst in band {y[i]:+.2f} dB at {f[i]:.3g} Hz")
            top = max(top, float(y[i]))
    a.axhline(0.0, color=STRUCTURE_COLORS["no_dob"], lw=0.8, ls=":", label="0 dB (three loops)")
    if limit_db is not None and np.isfinite(limit_db):
        a.plot(band_hz, [limit_db, limit_db], color=LIMIT_COLOR, lw=1.5, ls="-.", label=f"limit {limit_db:+g} dB")
        top = max(top, float(limit_db))
    a.axvspan(band_hz[0], band_hz[1], color="0.92", zorder=0, label="design band")
    a.set_ylim(top=top + 3.0)
    a.set_xlabel("frequency [Hz]")
    a.set_ylabel("|E_acc / E_0| [dB]")
    a.set_title("Fallback: ACC-DOB alone (Cfp = 0) against the three loops")
    a.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8, loc="lower left")
    return fig


# ------------------------------------------------------------------------------------ jitter budget
@dataclass(frozen=True)
class Budget:
    """One design's jitter budget as drawn: label, role (``three_loops``, ``paper``, ``tuned``),
    total and parts [urad RMS] (independent sources: the parts' variances add to the total's)."""

    label: str
    role: str
    total_urad: float
    parts_urad: dict[str, float]


def budget_segments(b: Budget) -> dict[str, float]:
    """Heights of the stacked segments [urad]: each part's share of the variance times the total.

    RMS parts add in quadrature, not linearly, so stacking the RMS values would overstate the
    total. A segment ``p_i^2 / total`` makes the bar exactly the total RMS with each part
    occupying its share of the variance.

    Examples
    --------
    >>> b = Budget("x", "tuned", 5.0, {"gyro white": 4.0, "ccd": 3.0})
    >>> {k: round(v, 6) for k, v in budget_segments(b).items()}
    {'gyro white': 3.2, 'ccd': 1.8}
    """
    return {k: v ** 2 / b.total_urad if b.total_urad > 0 else 0.0 for k, v in b.parts_urad.items()}


def jitter_figure(budgets: Sequence[Budget], *, title: str = "") -> Any:
    """Stacked bar per design of the line-of-sight jitter budget [urad RMS].

    Each bar's height is the design's total RMS; its segments are the contributions' shares of
    the variance (:func:`budget_segments`), coloured by
    :data:`dualdob.plotting.CONTRIBUTION_COLORS`; the total is written above the bar.

    Examples
    --------
    >>> fig = jitter_figure([Budget("three loops", "three_loops", 5.0, {"gyro white": 4.0, "ccd": 3.0})])
    >>> round(float(sum(p.get_height() for p in fig.axes[0].patches)), 6)
    5.0
    """
    fig, ax = new_figure(1, 1, figsize=(4.4, 4.2))
    a = ax[0, 0]
    x = np.arange(len(budgets))
    keys: list[str] = []
    for b in budgets:
        keys += [k for k in b.parts_urad if k not in keys]
    bottom = np.zeros(len(budgets))
    for k in keys:
        h = np.array([budget_segments(b).get(k, 0.0) for b in budgets])
        a.bar(x, h, 0.6, bottom=bottom, color=CONTRIBUTION_COLORS.get(k, "0.7"), edgecolor="white", lw=0.6, label=k)
        bottom += h
    top = max((b.total_urad for b in budgets), default=1.0)
    for xi, b in zip(x, budgets):
        a.text(xi, b.total_urad + 0.015 * top, f"{b.total_urad:.2f}", ha="center", va="bottom", fontsize=9)
    a.set_xticks(x, [b.label for b in budgets])
    a.set_ylim(0, top * 1.12)
    a.set_ylabel("line-of-sight jitter [urad RMS]")
    a.set_title(title or "Jitter budget (segments: share of the variance)", fontsize=10)
    a.grid(True, axis="y", alpha=0.3)
    a.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=len(keys), frameon=False)
    return fig
