"""Figures (matplotlib, Agg backend, written atomically), and the one palette of every figure.

The palette lives here, in the core, because the domain packages' figures (``dualdob/sysid/plot.py``,
``dualdob/sim/plots.py``) and the application's (``dualdob.app.figures``, the report) must draw the same
structure and the same design the same way: NO-DOB black, ACC-DOB blue, Dual-DOB red; the
tuned design solid and green where designs are compared on one curve, the paper's dashed and purple.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_path
from .errors import DualdobInputError

__all__ = ["IMAGE_FORMATS", "STRUCTURE_COLORS", "DESIGN_STYLES", "CONTRIBUTION_COLORS", "LIMIT_COLOR", "design_style",
           "check_image_path", "new_figure", "save_figure", "phase_deg"]

#: Colour of each loop structure in every figure.
STRUCTURE_COLORS = {"no_dob": "k", "acc_dob": "tab:blue", "dual_dob": "tab:red"}

#: Line style and colour of each design role in every figure (the colour is used where one
#: curve per design is drawn, e.g. ``|1 - Ga~ Cfa|``; structure curves keep the structure colour).
DESIGN_STYLES = {"tuned": {"ls": "-", "color": "tab:green"}, "paper": {"ls": "--", "color": "tab:purple"}}

#: Colour of each contribution of a jitter budget (stacked bars): none of the structure or design
#: colours, so a budget segment is never read as a loop or a design.
CONTRIBUTION_COLORS = {"disturbance": "tab:gray", "accel white": "tab:cyan", "gyro white": "tab:orange",
                       "ccd": "tab:olive"}

#: Colour of a goal's limit line (a bound the curves must stay under).
LIMIT_COLOR = "tab:brown"

#: File suffixes matplotlib writes.
IMAGE_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def check_image_path(path: str | Path, *, option: str = "{plot_path}") -> None:
    """Refuse, before any work is done, an image path whose folder is missing or whose suffix
    matplotlib cannot write.

    ``option`` names the path in messages: a flag, or (the default) a field written ``{field}``,
    which the command line words with its flag (:meth:`dualdob.errors.DualdobInputError.on`).

    Raises
    ------
    DualdobInputError
    """

    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise DualdobInputError.on(None, f"{option} {path}: folder {folder} does not exist; create it or choose another path")
    suffix = p.suffix.lower().lstrip(".")
    if suffix not in IMAGE_FORMATS:
        raise DualdobInputError.on(None, f"{option} {path}: unsupported image format {suffix or '(none)'!r}; "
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


def design_style(role: str) -> dict[str, str]:
    """Style of a design role: ``"paper"`` for the platform's paper design, anything else is tuned.

    Examples
    --------
    >>> design_style("paper")["ls"], design_style("tuned")["ls"]
    ('--', '-')
    """
    return dict(DESIGN_STYLES["paper" if role == "paper" else "tuned"])


def phase_deg(H: Any, *, reference: Any = None) -> np.ndarray:
    """Unwrapped phase [deg] of a frequency response ordered by frequency.

    Parameters
    ----------
    H : array_like of complex
        Response on an increasing frequency grid.
    reference : array_like of float, optional
        Unwrapped phase [deg] of a model at the same frequencies (e.g. a fit interpolated at
        the measured lines). Each value of ``H`` is then put on the branch (a multiple of 360
        deg) nearest the reference, which keeps sparse or noisy data beside its model where a
        sample-to-sample unwrap could jump.

    Returns
    -------
    ndarray
        Phase [deg], continuous across -180/+180.

    Examples
    --------
    >>> import numpy as np
    >>> H = np.exp(-1j * np.linspace(0, 3 * np.pi, 7))
    >>> float(phase_deg(H)[-1])
    -540.0
    >>> phase_deg(np.array([1j]), reference=np.array([-270.0]))
    array([-270.])
    """
    ph = np.degrees(np.angle(np.asarray(H)))
    if reference is None:
        return np.degrees(np.unwrap(np.radians(ph)))
    ref = np.asarray(reference, dtype=float)
    return ph + 360.0 * np.round((ref - ph) / 360.0)
