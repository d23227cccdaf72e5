"""Simulated against predicted line-of-sight jitter under a random base motion of a given spectrum.

This joins two domain packages, the multi-rate simulator (:mod:`dualdob.sim`) and the loop-algebra
budget (:mod:`dualdob.loops.jitter`), so it sits in the application layer: the simulator runs the
random base motion, the budget predicts its RMS, and this module puts them side by side
(``dualdob verify --disturbance-psd``).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace as _replace
from typing import Any, Callable, Sequence

import numpy as np

from dualdob.discretize import DiscreteDesign
from dualdob.errors import SpecificationError
from dualdob.loops.jitter import jitter_budget
from dualdob.platform import Design, Platform
from dualdob.sim.disturbance import RandomPhaseMultisine
from dualdob.sim.loop import STRUCTURES, build_loop, noise_sequences, run_setup
from dualdob.sim.stability import require_stable

__all__ = ["JitterRow", "JitterVerifyResult", "verify_jitter"]


@dataclass(frozen=True)
class JitterRow:
    """One structure under random base motion.

    Attributes
    ----------
    structure : str
        ``no_dob``, ``acc_dob`` or ``dual_dob``.
    predicted : dualdob.loops.jitter.JitterBudget
        The budget of :func:`dualdob.loops.jitter.jitter_budget` (record = analysis window).
    measured_rad : list of float
        Simulated line-of-sight RMS over the analysis window, one per seed [rad].
    measured_disturbance_rad : list of float
        The same run without sensor noise, per seed [rad] (the disturbance part alone).
    """

    structure: str
    predicted: Any
    measured_rad: list[float]
    measured_disturbance_rad: list[float]

    def to_dict(self) -> dict[str, Any]:
        return {"structure": self.structure, "predicted": self.predicted.to_dict(),
                "measured_urad": [v * 1e6 for v in self.measured_rad],
                "measured_disturbance_urad": [v * 1e6 for v in self.measured_disturbance_rad]}


@dataclass(frozen=True)
class JitterVerifyResult:
    """Result of :func:`verify_jitter`: rows per structure and the settings."""

    rows: list[JitterRow]
    settings: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"jitter": [r.to_dict() for r in self.rows], "settings": dict(self.settings), "units": "urad"}


def verify_jitter(platform: Platform, design: Design, psd: Any, *, seeds: Sequence[int] = (0,),
                  duration_s: float = 20.0, transient_s: float | None = None, noise: bool = True,
                  discrete: DiscreteDesign | None = None,
                  progress: Callable[[int], Any] | None = None) -> JitterVerifyResult:
    """Simulated vs predicted line-of-sight RMS under random base motion of spectrum ``psd``.

    Per seed, the base motion is a :class:`~dualdob.sim.disturbance.RandomPhaseMultisine` of
    ``psd`` whose period is the analysis window ``duration_s - transient_s`` (so the window
    holds whole periods of every line), and the sensors' white noise of ``platform.noise`` is
    drawn from an independent stream of the same seed. The sensor *drifts* (bias random
    walks) are switched off: they are not stationary and not in the budget
    (:mod:`dualdob.loops.noise`); ``dualdob verify`` with sinusoids simulates them. Each
    structure (three loops, ACC-DOB = ``design`` with ``Cfp = 0``, Dual-DOB) runs twice per
    seed: with noise (the total) and without (the disturbance part).

    Parameters
    ----------
    platform : Platform
    design : Design
    psd : dualdob.psdfile.DisturbancePSD
    seeds : sequence of int
    duration_s, transient_s : float
        Simulated time and start of the analysis window [s] (default half the duration).
    noise : bool
        Sensor white noise in the "total" runs.
    discrete : DiscreteDesign, optional
    progress : callable, optional

    Returns
    -------
    JitterVerifyResult

    Raises
    ------
    SpecificationError, UnstableDesignError
    """

    tr = _analysis_start(duration_s, transient_s, seeds)
    white = _replace(platform.noise, accel_bias_instability=0.0, gyro_bias_instability=0.0)
    pw = platform.with_changes(noise=white)
    require_stable(platform, design, discrete=discrete, structures=("acc_dob", "dual_dob"))
    fs = platform.rates.fast_hz
    N = max(platform.rates.ratio, int(round(duration_s * fs)))
    k0 = int(np.ceil(tr * fs))
    window_s = (N - k0) / fs
    meas, meas_d = _simulated_rms(pw, design, discrete, psd, seeds, N, k0, noise, progress)
    rows = [JitterRow(st, _predicted(pw, design, psd, st, window_s, noise), meas[st], meas_d[st]) for st in STRUCTURES]
    settings = {"platform": platform.name, "design": design.name, "psd": psd.to_dict(), "seeds": [int(s) for s in seeds],
                "duration_s": float(duration_s), "transient_s": tr, "window_s": window_s, "noise": bool(noise),
                "drifts": "off (not stationary; not in the budget)",
                "disturbance": "random-phase multisine of the PSD, lines at multiples of 1/window",
                "discrete": "given" if discrete is not None else "f64 (dualdob.discretize.discretize_design)"}
    return JitterVerifyResult(rows, settings)


def _analysis_start(duration_s: float, transient_s: float | None, seeds: Sequence[int]) -> float:
    """The start of the analysis window [s] (default half the duration), the run's settings checked."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise SpecificationError.on(None, f"{{duration_s}} must be a positive number of seconds, got {duration_s!r}")
    tr = duration_s / 2 if transient_s is None else float(transient_s)
    if not 0 <= tr < duration_s:
        raise SpecificationError(f"transient {tr:g} s must lie in [0, duration {duration_s:g} s)")
    if not seeds:
        raise SpecificationError("verify_jitter needs at least one seed")
    return tr


def _simulated_rms(pw: Platform, design: Design, discrete: DiscreteDesign | None, psd: Any, seeds: Sequence[int],
                   N: int, k0: int, noise: bool,
                   progress: Callable[[int], Any] | None) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Per structure, the simulated LOS RMS [rad] from sample ``k0`` of ``N`` for each seed: total, and disturbance part."""
    fs = pw.rates.fast_hz
    t = np.arange(N) / fs
    window_s = (N - k0) / fs
    setups = {st: build_loop(pw, None if st == "no_dob" else design, structure=st,
                             discrete=None if st == "no_dob" else discrete) for st in STRUCTURES}
    meas: dict[str, list[float]] = {st: [] for st in STRUCTURES}
    meas_d: dict[str, list[float]] = {st: [] for st in STRUCTURES}
    z = np.zeros(N)
    zc = np.zeros(N // pw.rates.ratio + 1)
    for seed in seeds:
        s_dist, s_noise = np.random.SeedSequence(int(seed)).spawn(2)
        thd, wd, ad = RandomPhaseMultisine.from_psd(psd, window_s, s_dist).signals(t)
        na, nw, nth = noise_sequences(pw, N, s_noise, enabled=noise)
        for st in STRUCTURES:
            out = run_setup(setups[st], thd=thd, wd=wd, ad=ad, na=na, nw=nw, nth=nth, progress=progress)
            meas[st].append(float(np.sqrt(np.mean(out[k0:, 0] ** 2))))
            out = run_setup(setups[st], thd=thd, wd=wd, ad=ad, na=z, nw=z, nth=zc, progress=progress)
            meas_d[st].append(float(np.sqrt(np.mean(out[k0:, 0] ** 2))))
    return meas, meas_d


def _predicted(pw: Platform, design: Design, psd: Any, st: str, window_s: float, noise: bool) -> Any:
    """The budget of structure ``st`` over the window (its disturbance part alone without noise)."""
    pred = jitter_budget(pw, None if st == "no_dob" else design, psd, structure=st, record_s=window_s,
                         label={"no_dob": "three loops", "acc_dob": f"{design.name} (Cfp = 0)",
                                "dual_dob": design.name}[st])
    if not noise:
        pred = _replace(pred, parts_rad={k: (v if k == "disturbance" else 0.0) for k, v in pred.parts_rad.items()},
                        total_rad=pred.parts_rad["disturbance"])
    return pred
