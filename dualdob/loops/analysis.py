"""Analysis of a design on a platform: rejection, observer bounds, stability, margins.

This is what ``dualdob analyze`` prints; :func:`analyze` returns it as a typed result.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualdob.errors import SpecificationError
from dualdob.platform import Design, Platform
from dualdob.sim import multirate_stability

from .algebra import LoopBlocks, LoopResponse, frequency_grid, hz_to_rad, loop_response
from .closedloop import DEFAULT_PADE_ORDER, StabilityReport, continuous_stability
from .diskmargin import DiskMargins, disk_margins
from .margins import LoopMargins, loop_margins

__all__ = ["Analysis", "analyze", "check_freqs", "db", "dense_grid_hz"]


def db(x: Any) -> np.ndarray:
    """``20 log10 |x|`` [dB]."""
    return 20.0 * np.log10(np.abs(np.asarray(x)))


def dense_grid_hz(platform: Platform, n: int = 4000, f_min_hz: float = 0.01) -> np.ndarray:
    """Log-spaced grid from ``f_min_hz`` to the fast loop's Nyquist frequency [Hz]."""
    return frequency_grid(f_min_hz, platform.rates.nyquist_hz, n)


def check_freqs(freqs_hz: Any, platform: Platform, *, option: str = "{freqs_hz}") -> np.ndarray:
    """Validate analysis frequencies [Hz]: non-empty, finite, > 0, below the fast Nyquist.

    ``option`` names them in messages: a flag, or (the default) a field written ``{field}``, which
    the command line words with its flag (:meth:`dualdob.errors.DualdobInputError.on`).

    Raises
    ------
    SpecificationError
    """
    f = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
    nyq = platform.rates.nyquist_hz
    if f.size == 0:
        raise SpecificationError.on(None, f"{option}: no frequencies given; pass e.g. {option} 1,2,3,10")
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise SpecificationError.on(None, f"{option}: frequencies must be positive numbers in Hz, got {f.tolist()}")
    if np.any(f >= nyq):
        raise SpecificationError.on(
            None, f"{option}: {f.max():g} Hz is at or above the fast loop's Nyquist frequency {nyq:g} Hz; "
            "use lower frequencies"
        )
    return f


@dataclass(frozen=True)
class Analysis:
    """Result of :func:`analyze`.

    Attributes
    ----------
    freqs_hz : ndarray
        Requested frequencies [Hz].
    response : LoopResponse
        Closed-loop responses at ``freqs_hz``.
    dense : LoopResponse
        Closed-loop responses on a dense grid up to the fast Nyquist frequency.
    small_gain_max, small_gain_freq_hz : float
        Max over the dense grid of ``|Cfp| |D B - Gp~ D~ A| / |P0|`` and where [Hz].
    small_gain_acc_max, small_gain_acc_freq_hz : float
        Max of ``|(Ga - Ga~) Cfa| / |P3|`` and where [Hz].
    acc_dob_max, acc_dob_freq_hz : float
        Max of ``|1 - Ga~ Cfa|`` and where [Hz].
    stability : StabilityReport
        Continuous loop, delays as Padé approximants.
    multirate : dualdob.sim.MultirateStability
        The exact discrete multi-rate loop (spectral radius over one CCD frame).
    margins : dict of str to LoopMargins
        Margins of the dual-DOB loops (``acceleration``, ``velocity``, ``position``).
    margins_three_loop : dict of str to LoopMargins
        The same without observers.
    blocks : LoopBlocks
    disk : DiskMargins
        Balanced disk margins at the loop-breaking points u, r_a, v (:mod:`.diskmargin`).
    disk_three_loop : DiskMargins
        The same without observers.
    """

    freqs_hz: np.ndarray
    response: LoopResponse
    dense: LoopResponse
    small_gain_max: float
    small_gain_freq_hz: float
    small_gain_acc_max: float
    small_gain_acc_freq_hz: float
    acc_dob_max: float
    acc_dob_freq_hz: float
    stability: StabilityReport
    multirate: Any
    margins: dict[str, LoopMargins]
    margins_three_loop: dict[str, LoopMargins]
    blocks: LoopBlocks
    disk: DiskMargins | None = None
    disk_three_loop: DiskMargins | None = None
    design_name: str = ""
    platform_source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The ``dualdob analyze --json`` object."""
        r = self.response
        e0, ea, ed = db(r.E0), db(r.Eacc), db(r.Edual)
        return {
            "platform": self.platform_source,
            "design": self.design_name,
            "freqs_hz": self.freqs_hz.tolist(),
            "E0_db": e0.tolist(),
            "Eacc_db": ea.tolist(),
            "Edual_db": ed.tolist(),
            "improvement_acc_db": (ea - e0).tolist(),
            "improvement_dual_db": (ed - e0).tolist(),
            "delay_s": self.blocks.delay_s,
            "model_delay_s": self.blocks.model_delay_s,
            "plant_delay_s": self.blocks.plant_delay_s, "Ga_delay_s": self.blocks.Ga_delay_s,
            "stable": bool(self.stability.stable and self.multirate.stable),
            "stability": {"method": self.stability.method, "max_real_part": self.stability.max_real_part,
                          "stable": self.stability.stable},
            "stability_multirate": {"method": self.multirate.method, "spectral_radius": self.multirate.spectral_radius,
                                    "stable": self.multirate.stable},
            "small_gain_max": self.small_gain_max,
            "small_gain_freq_hz": self.small_gain_freq_hz,
            "small_gain_acc_max": self.small_gain_acc_max,
            "small_gain_acc_freq_hz": self.small_gain_acc_freq_hz,
            "acc_dob_max": {"value": self.acc_dob_max, "freq_hz": self.acc_dob_freq_hz},
            "margins": {k: v.to_dict() for k, v in self.margins.items()},
            "margins_three_loop": {k: v.to_dict() for k, v in self.margins_three_loop.items()},
            "disk_margins": self.disk.to_dict() if self.disk is not None else None,
            "disk_margins_three_loop": self.disk_three_loop.to_dict() if self.disk_three_loop is not None else None,
            "blocks": self.blocks.blocks_dict(),
        }


def analyze(platform: Platform, design: Design | None, freqs_hz: Any, *,
            pade_order: int = DEFAULT_PADE_ORDER) -> Analysis:
    """Analyse ``design`` on ``platform`` at ``freqs_hz`` [Hz].

    Parameters
    ----------
    platform : Platform
    design : Design or None
        ``None`` analyses the three-loop structure (no observers).
    freqs_hz : array_like
        Frequencies of the rejection table [Hz].
    pade_order : int
        Padé order of each delay in the stability check.

    Returns
    -------
    Analysis
    """

    f = check_freqs(freqs_hz, platform)
    blocks = LoopBlocks.from_platform(platform, design)
    resp = loop_response(blocks, hz_to_rad(f))
    fd = dense_grid_hz(platform)
    dense = loop_response(blocks, hz_to_rad(fd))
    i_sg = int(np.nanargmax(dense.small_gain_p))
    i_sa = int(np.nanargmax(dense.small_gain_a))
    da = np.abs(dense.Da)
    i_da = int(np.argmax(da))
    three = LoopBlocks.from_platform(platform, None)
    return Analysis(
        freqs_hz=f,
        response=resp,
        dense=dense,
        small_gain_max=float(dense.small_gain_p[i_sg]),
        small_gain_freq_hz=float(fd[i_sg]),
        small_gain_acc_max=float(dense.small_gain_a[i_sa]),
        small_gain_acc_freq_hz=float(fd[i_sa]),
        acc_dob_max=float(da[i_da]),
        acc_dob_freq_hz=float(fd[i_da]),
        stability=continuous_stability(blocks, pade_order=pade_order),
        multirate=multirate_stability(platform, design),
        margins=loop_margins(blocks),
        margins_three_loop=loop_margins(three),
        blocks=blocks,
        disk=disk_margins(blocks, fd, resp=dense),
        disk_three_loop=disk_margins(three, fd),
        design_name=design.name if design is not None else "three-loop",
        platform_source=platform.source,
    )
