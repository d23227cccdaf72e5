"""Figures (matplotlib, Agg backend, written atomically)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .atomic import atomic_path

__all__ = ["IMAGE_FORMATS", "check_image_path", "new_figure", "save_figure", "plot_rejection"]

#: File suffixes matplotlib writes.
IMAGE_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def check_image_path(path: str | Path, *, option: str = "--plot") -> None:
    """Refuse, before any work is done, an image path whose folder is missing or whose suffix
    matplotlib cannot write.

    Raises
    ------
    DualdobInputError
    """
    from .errors import DualdobInputError

    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise DualdobInputError(f"{option} {path}: folder {folder} does not exist; create it or choose another path")
    suffix = p.suffix.lower().lstrip(".")
    if suffix not in IMAGE_FORMATS:
        raise DualdobInputError(f"{option} {path}: unsupported image format {suffix or '(none)'!r}; "
                                f"use one of {', '.join(IMAGE_FORMATS)}, e.g. {p.with_suffix('.png').name}")


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float] = (8.0, 6.0)) -> tuple[Any, Any]:
    """A matplotlib figure and axes on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=figsize, squeeze=False)
    return fig, axes


def save_figure(fig: Any, path: str | Path) -> None:
    """Save ``fig`` to ``path`` atomically (format from the suffix) and close it."""
    import matplotlib.pyplot as plt

    check_image_path(path)

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)


def plot_rejection(path: str | Path, f_hz: np.ndarray, curves: Sequence[tuple[str, np.ndarray, dict]],
                   acc_dob: Sequence[tuple[str, np.ndarray]], *, band_hz: tuple[float, float] | None = None,
                   title: str = "") -> None:
    """Rejection curves (paper Fig. 12 style) above ``|1 - Ga~ Cfa|``.

    Parameters
    ----------
    path : path-like
        Output image.
    f_hz : ndarray
        Frequencies [Hz].
    curves : sequence of (label, complex response, matplotlib style dict)
        Drawn as ``20 log10 |E|`` [dB].
    acc_dob : sequence of (label, complex ``1 - Ga~ Cfa``)
    band_hz : (lo, hi), optional
        Shaded design band [Hz].
    """
    fig, ax = new_figure(2, 1, figsize=(8.0, 7.0))
    a0, a1 = ax[0, 0], ax[1, 0]
    for label, resp, style in curves:
        a0.semilogx(f_hz, 20 * np.log10(np.abs(resp)), label=label, **style)
    a0.set_ylabel("|theta / theta_d| [dB]")
    a0.set_title(title or "Disturbance rejection")
    a0.grid(True, which="both", alpha=0.3)
    a0.legend(loc="lower right")
    for label, resp in acc_dob:
        a1.semilogx(f_hz, 20 * np.log10(np.abs(resp)), label=label)
    a1.axhline(0.0, color="k", lw=0.8, ls=":")
    a1.set_ylabel("|1 - Ga~ Cfa| [dB]")
    a1.set_xlabel("frequency [Hz]")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(loc="lower right")
    if band_hz is not None:
        for a in (a0, a1):
            a.axvspan(band_hz[0], band_hz[1], color="0.9", zorder=0)
    save_figure(fig, path)
