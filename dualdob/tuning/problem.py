r"""The tuning problem: specification, frequency grids and the affine forms of the cone programs.

Cost (the one metric the tuner reports and minimises)
    ``J = (1/K) sum_k 20 log10 |E_dual(j w_k) / E_0(j w_k)|`` over ``K = 200`` log-spaced
    frequencies of the band [dB]: the band-average improvement over three loops.

Constraints (``ratio`` below means ``|E_dual| / |E_0|``), each with a CLI option:

* in band: ``ratio <= 10^(max_inband_excess_db/20)`` (``--max-inband-excess-db``, 0.5 dB);
* in band: ``ratio >= 10^(-max_inband_depth_db/20)`` (``--max-inband-depth-db``, 20 dB): no band
  frequency is credited with more than this rejection. Without it the log-average can be
  gamed: a free numerator can put a zero of ``1 - Ga~ Cfa`` exactly on a grid frequency
  (``log 0 = -inf``), a notch that is not there between the grid points. The paper's design
  reaches -15 dB at 11 Hz, inside the default;
* outside the band: ``ratio <= 10^(out_band_tol_db/20)`` (``--out-band-tol-db``, 3 dB);
* everywhere: ``|E_dual| <= 10^(peak_db/20)`` (``--peak-db``, 6 dB, a modulus margin of 0.5);
* small gain (DESIGN.md §2): ``|Cfp| |D B - Gp~ D~ A| / |P0| <= 1 - margin`` and
  ``|(Ga - Ga~) Cfa| / |P3| <= 1 - margin`` (``--small-gain-margin``, 0.5), on the model and on
  the measured FRF of ``model.json`` (the data replace ``Ga``);
* ``|1 - Ga~ Cfa| <= limit`` (``--acc-dob-limit``, 1.0) where it is attainable: where
  ``Re Ga~(jw) >= 0``, at and above the model's resonance. Below it ``Ga~ ~ -Ka w^2/wn^2`` is
  negative real, and any ``Cfa`` whose phase there lies within +-90 deg (every member of the
  paper family below its notch) gives ``|1 - Ga~ Cfa| > 1`` (DESIGN.md §4); the maximum in that
  region is reported, not bounded;
* optionally the white-noise line-of-sight RMS (:mod:`dualdob.loops.noise`, 10 s record) no
  more than ``--max-noise-increase-db`` above the three loops' (off by default; the value is
  always reported). It is imposed in the SLSQP refinement and in every exact check (an MM
  step that breaks it is refused), not inside the cone programs;
* nominal stability, checked after solving (:func:`dualdob.tuning.optimize.check_stability`).

Every constraint is a row family of :mod:`dualdob.tuning.goals` (``c |N| <= L |M|`` with
``N``, ``M`` kernel quantities), built here from the specification (:func:`build_goals`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Callable

import numpy as np

from dualdob.constraints import CONSTRAINTS as C
from dualdob.constraints import Constraint, on_region, small_gain
from dualdob.errors import DualdobInputError, OptionError, SpecificationError
from dualdob.firmware.realisability import min_notch_hz, model_pole_refusal
from dualdob.firmware.targets import TUNE_TARGETS, resolve_target
from dualdob.loops.algebra import Grid, LoopBlocks, frequency_grid, in_band, loop_terms
from dualdob.loops.diskmargin import alpha_for_margins, disk_gm_pm, disk_margins
from dualdob.lti import Rational
from dualdob.platform import Platform
from dualdob.psdfile import PSDFileError

from .families import Family, Theta, theta_bounds
from .goals import BandAverage, GoalSet, IntegralGoal, IntegralObjective, RowFamily
from .region import ConfidenceRegion, region_grids

__all__ = ["TuneSpec", "TuneContext", "build_goals", "evaluate", "Evaluation", "REPORT_FREQS_HZ", "N_BAND", "N_WIDE",
           "NoiseGrid", "dense_check", "dense_goals", "excess", "DENSE_TOLERANCE", "N_DENSE", "robust_grids", "perturbed_ga",
           "plant_rows", "REGION_BAND_STEP"]

#: Frequencies of the predicted-rejection table of design.json [Hz].
REPORT_FREQS_HZ = (1.0, 2.0, 3.0, 5.0, 10.0, 15.0, 20.0)
#: Number of log-spaced in-band frequencies of the cost.
N_BAND = 200
#: Number of log-spaced frequencies of the wide grid (0.05 Hz to the fast Nyquist frequency).
N_WIDE = 120
#: Lowest frequency of the wide grid [Hz].
F_WIDE_LO = 0.05
#: Points and lowest frequency [Hz] of the disk-margin grid (up to the fast Nyquist frequency):
#: the peaks of |S - 1/2| sit between ~2 Hz and a few hundred Hz, 4 % apart in frequency here;
#: the dense check (20000 points) re-evaluates them between the points.
N_DISK = 240
F_DISK_LO = 0.1
#: Each confidence-region plant is on the band's points and the wide grid; its rows use every
#: REGION_BAND_STEP-th band point, except the depth floor, which uses all: the floor binds at
#: the sharp minima of ``|E_dual/E_0|``, which move with the plant and fall between coarser
#: points (docs/tuning.md measures both).
REGION_BAND_STEP = 4
REGION_DEPTH_STEP = 1
#: Kernel quantities of the jitter goal's rows: base motion (E_dual = Num/Den), then the noises.
JITTER_NUMS = ("Num", "noise_acc", "noise_gyro", "noise_ccd")
#: Relative backoff of the disk-margin rows on the tuning grid (see :func:`build_goals`).
DISK_BACKOFF = 2e-3
#: Backoff [dB] of the depth floor on the tuning grid with a confidence region: the floor binds
#: there at sharp minima of ``|E_dual/E_0|`` on several plants at once, which dipped 2e-3 dB below
#: it between the band's points (the identified reference model, docs/tuning.md); 0.01 dB holds it
#: between them with 5x that to spare. Without a region the floor is held on the points as it is.
DEPTH_BACKOFF_DB = 0.01


@dataclass(frozen=True)
class TuneSpec:
    """What ``dualdob tune`` is asked for (the CLI options, with their defaults).

    Attributes
    ----------
    band_hz : (float, float)
        Design band [Hz].
    family : str
        ``"fixed-order"`` (default: it meets target (b) with the identified model, where the
        paper family ends 0.03 dB short of the paper's design) or ``"paper"``.
    order : int or None
        Order of the fixed-order family (default 3).
    max_inband_excess_db : float
        In-band bound on ``20 log10 |E_dual/E_0|`` [dB].
    max_inband_depth_db : float
        In band, ``20 log10 |E_dual/E_0| >= -max_inband_depth_db`` [dB] (``inf`` drops it).
    out_band_tol_db : float
        Out-of-band bound on ``20 log10 |E_dual/E_0|`` [dB].
    peak_db : float
        Bound on ``20 log10 |E_dual|`` at every frequency [dB].
    small_gain_margin : float
        Both small-gain ratios are kept ``<= 1 - margin``.
    acc_dob_limit : float
        Bound on ``|1 - Ga~ Cfa|`` where attainable (``inf`` to drop it).
    robust_ka, robust_wn, robust_xi : float
        Relative half-widths of the robustness set (its vertices carry small-gain rows).
    robust_latency_frames : int
        CCD latency deviation of the robustness set [frames].
    max_noise_increase_db : float
        Bound on ``20 log10`` of the white-noise LOS RMS over the three loops' (``inf``: off;
        at least 0: the search starts from three loops).
    coef_bound : float
        Box on the (scaled) linear coefficients, ``|x_i| <= coef_bound``
        (:meth:`dualdob.tuning.families.Family.x_bounds`).
    min_disk_gm_db, min_disk_pm_deg : float or None
        Balanced disk margin goals at the break points u, r_a, v (:mod:`dualdob.loops.diskmargin`):
        ``alpha_p >= alpha(gm, pm)`` at each point. ``None`` (the defaults) means 6 dB and 30 deg,
        relaxed at a point to the three loops' own disk margin there when that is lower (a
        design need not be more robust than the loops it is added to); an explicit value is
        imposed as given and refused when even three loops miss it.
    acc_only_excess_db : float
        Fallback goal, acceleration observer alone (``Cfp = 0``): in band
        ``20 log10 |E_acc / E_0| <= this`` [dB] (``inf``: reported only).
    firmware_format : str
        The firmware target (:mod:`dualdob.firmware.targets`): the returned design must pass the
        exporter's measured-accuracy check of the realisation that target runs
        (:func:`dualdob.firmware.check_realisable`). ``"delta-f32"`` (default, the header's
        ``_REF`` arrays in float32: the notch box's lower edge is the band's), ``"cmsis-f32"``,
        ``"cmsis-f64"``, ``"q31"``, ``"q15"``; ``"none"`` skips it.
    objective : str
        ``"band"`` (the band average of ``20 log10 |E_dual/E_0|``) or ``"jitter"`` (the predicted
        line-of-sight variance under ``disturbance_psd`` plus the sensors' white noise,
        :mod:`dualdob.loops.jitter`, as ``10 log10 (V / V_three_loops)`` [dB]).
    disturbance_psd : dualdob.psdfile.DisturbancePSD or None
        Base-motion spectrum (``--disturbance-psd``); needed by ``objective="jitter"``, and when
        given the jitter budget is reported.
    robust_margin : float
        On the robustness set both small-gain ratios are kept ``<= 1 - robust_margin``. The
        set's plants are already perturbed, so they need only a certificate of stability
        (ratio ``< 1``, DESIGN.md §2) with a smaller margin than the nominal model; with the
        nominal margin there as well, the latency vertices alone kept the paper family 0.03 dB
        short of the paper's design on an identified model.
    """

    band_hz: tuple[float, float] = (1.0, 20.0)
    family: str = "fixed-order"
    order: int | None = None
    max_inband_excess_db: float = 0.5
    max_inband_depth_db: float = 20.0
    out_band_tol_db: float = 3.0
    peak_db: float = 6.0
    small_gain_margin: float = 0.5
    acc_dob_limit: float = 1.0
    robust_ka: float = 0.2
    robust_wn: float = 0.1
    robust_xi: float = 0.3
    robust_latency_frames: int = 1
    robust_margin: float = 0.2
    max_noise_increase_db: float = float("inf")
    coef_bound: float = 20.0
    min_disk_gm_db: float | None = None
    min_disk_pm_deg: float | None = None
    acc_only_excess_db: float = 3.0
    firmware_format: str = "delta-f32"
    objective: str = "band"
    disturbance_psd: Any = None

    def relaxed(self, **kw: Any) -> "TuneSpec":
        """A copy with some options changed.

        Examples
        --------
        >>> TuneSpec().relaxed(max_inband_excess_db=6.0).max_inband_excess_db
        6.0
        """
        return replace(self, **kw)

    def validate(self, platform: Platform) -> None:
        """Refuse contradictory or meaningless options (one line naming the option by field name).

        Raises
        ------
        OptionError
            Its ``field`` names the option; the command line shows its flag instead.
        PSDFileError
            The disturbance spectrum does not cover the band.
        """
        E = OptionError
        lo, hi = self.band_hz
        nyq = platform.rates.nyquist_hz
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0:
            raise E("band_hz", f"frequencies must be positive and finite, got {lo:g}-{hi:g} Hz")
        if hi <= lo:
            raise E("band_hz", f"{lo:g}-{hi:g} Hz is reversed or empty; give LOW-HIGH, e.g. 1-20Hz")
        if hi >= nyq:
            raise E("band_hz", f"upper edge {hi:g} Hz is beyond the fast loop's Nyquist frequency {nyq:g} Hz; "
                    "choose a band below it")
        if self.family not in ("paper", "fixed-order"):
            raise E("family", f"unknown family {self.family!r}; choose paper or fixed-order")
        if self.family == "paper" and self.order is not None:
            raise E("order", "the paper family has a fixed order; use {family} fixed-order {order} N")
        if self.order is not None and not (2 <= self.order <= 6):
            raise E("order", f"{self.order} is outside 2..6")
        if not (0.0 <= self.small_gain_margin < 1.0):
            raise E("small_gain_margin", f"{self.small_gain_margin:g} must lie in [0, 1) "
                    "(the ratios are kept <= 1 - margin)")
        if np.isnan(self.max_noise_increase_db) or self.max_noise_increase_db < 0:
            raise E("max_noise_increase_db", f"{self.max_noise_increase_db:g} must be >= 0 dB or "
                    "'inf' (off): the search starts from three loops, which sit at 0 dB")
        if not (np.isfinite(self.coef_bound) and self.coef_bound > 0):
            raise E("coef_bound", f"{self.coef_bound:g} must be a positive number")
        if np.isfinite(self.max_noise_increase_db):
            nz = platform.noise
            if nz.accel_noise_density == 0 and nz.gyro_arw == 0 and nz.ccd_noise_rms == 0:
                raise E("max_noise_increase_db", "the platform's sensors have no white noise "
                        "(noise levels all zero); drop the option or set [noise] in the platform file")
        if not (0.0 <= self.robust_margin < 1.0):
            raise E("robust_margin", f"{self.robust_margin:g} must lie in [0, 1) "
                    "(the robust-set ratios are kept <= 1 - margin)")
        if not self.acc_dob_limit > 0:
            raise E("acc_dob_limit", f"{self.acc_dob_limit:g} must be > 0")
        if self.peak_db < 0.0:
            raise E("peak_db", f"{self.peak_db:g} dB contradicts the physics: |E_dual| -> 1 (0 dB) "
                    "at high frequency, so the peak bound must be >= 0 dB")
        if self.max_inband_excess_db < -60 or self.out_band_tol_db < 0.0:
            raise E("out_band_tol_db", "must be >= 0 dB (E_dual = E_0 far outside the band); "
                    "{max_inband_excess_db} must be > -60 dB")
        for name, v in (("robust_ka", self.robust_ka), ("robust_wn", self.robust_wn), ("robust_xi", self.robust_xi)):
            if not (0.0 <= v < 0.9):
                raise E(name, f"relative half-width {v:g} must lie in [0, 0.9)")
        if not (0 <= self.robust_latency_frames <= 5):
            raise E("robust_latency_frames", f"{self.robust_latency_frames} frames must lie in 0..5")
        if not self.max_inband_depth_db > 0:
            raise E("max_inband_depth_db", f"{self.max_inband_depth_db:g} must be > 0 dB")
        for name, v in (("max_inband_excess_db", self.max_inband_excess_db),
                        ("out_band_tol_db", self.out_band_tol_db), ("peak_db", self.peak_db)):
            if not np.isfinite(v):
                raise E(name, "must be a finite number of dB")
        if self.min_disk_gm_db is not None and not (np.isfinite(self.min_disk_gm_db) and self.min_disk_gm_db >= 0):
            raise E("min_disk_gm_db", f"{self.min_disk_gm_db:g} must be a finite number >= 0 dB")
        if self.min_disk_pm_deg is not None and not (0 <= self.min_disk_pm_deg < 90):
            raise E("min_disk_pm_deg", f"{self.min_disk_pm_deg:g} must lie in [0, 90) deg "
                    "(a balanced disk margin gives at most 90 deg)")
        if np.isnan(self.acc_only_excess_db) or self.acc_only_excess_db < 0:
            raise E("acc_only_excess_db", f"{self.acc_only_excess_db:g} must be >= 0 dB or 'inf' "
                    "(three loops, which the search starts from, sit at 0 dB)")
        if self.objective not in ("band", "jitter"):
            raise E("objective", f"unknown objective {self.objective!r}; choose band or jitter")
        if self.objective == "jitter" and self.disturbance_psd is None:
            raise E(None, "{objective} jitter needs {disturbance_psd} FILE (the base-motion spectrum); "
                    "e.g. the bundled base_rate_flat_1-20Hz.csv")
        if self.disturbance_psd is not None:
            try:
                self.disturbance_psd.check_covers(self.band_hz, "{band_hz}")
            except PSDFileError as exc:   # its message names the band option: as a field, for the caller to name
                raise OptionError(None, exc.template) from None
        try:
            resolve_target(self.firmware_format, allow_none=True)
        except DualdobInputError:
            raise E("firmware_format", f"unknown target {self.firmware_format!r}; choose from {', '.join(TUNE_TARGETS)}") from None

    def to_dict(self) -> dict[str, Any]:
        return {"band_hz": list(self.band_hz), "family": self.family, "order": self.order,
                "max_inband_excess_db": self.max_inband_excess_db,
                "max_inband_depth_db": None if not np.isfinite(self.max_inband_depth_db) else self.max_inband_depth_db,
                "out_band_tol_db": self.out_band_tol_db,
                "peak_db": self.peak_db, "small_gain_margin": self.small_gain_margin,
                "acc_dob_limit": None if not np.isfinite(self.acc_dob_limit) else self.acc_dob_limit,
                "robust_set": {"Ka": self.robust_ka, "wn": self.robust_wn, "xi": self.robust_xi,
                               "ccd_latency_frames": self.robust_latency_frames,
                               "small_gain_margin": self.robust_margin},
                "max_noise_increase_db": None if not np.isfinite(self.max_noise_increase_db)
                else self.max_noise_increase_db, "coef_bound": self.coef_bound,
                "min_disk_gm_db": self.min_disk_gm_db, "min_disk_pm_deg": self.min_disk_pm_deg,
                "acc_only_excess_db": None if not np.isfinite(self.acc_only_excess_db) else self.acc_only_excess_db,
                "firmware_format": self.firmware_format, "objective": self.objective,
                "disturbance_psd": None if self.disturbance_psd is None else self.disturbance_psd.to_dict()}

    def disk_alpha(self, alpha_three: dict[str, float]) -> dict[str, float]:
        """The disk-margin goal ``alpha_p`` at each break point (rule in the class docstring).

        Parameters
        ----------
        alpha_three : dict of str to float
            The three loops' own disk margin at ``u``, ``r_a``, ``v``.

        Raises
        ------
        OptionError
            An explicit goal that even three loops miss (names the goal and what they reach).
        """
        explicit = self.min_disk_gm_db is not None or self.min_disk_pm_deg is not None
        gm = 6.0 if self.min_disk_gm_db is None and not explicit else self.min_disk_gm_db
        pm = 30.0 if self.min_disk_pm_deg is None and not explicit else self.min_disk_pm_deg
        req = alpha_for_margins(gm, pm)
        out = {}
        for p, a3 in alpha_three.items():
            if explicit and a3 < req:
                g3, p3 = disk_gm_pm(a3)
                opt = "min_disk_gm_db" if gm is not None and alpha_for_margins(gm_db=gm) > a3 else "min_disk_pm_deg"
                raise OptionError(
                    opt, f"even three loops (no observers) reach only a disk margin of {float(g3):.2f} dB / "
                    f"{float(p3):.1f} deg at {p}; ask for at most that, or drop the option for the default rule; the "
                    "platform's controllers Ca, Cv, Cp are the likely cause (see 'dualdob platform check', "
                    "'dualdob platform init {platform.init.design}')")
            out[p] = float(min(req, a3)) if not explicit else float(req)
        return out


@dataclass
class NoiseGrid:
    """The white-noise budget on the tuner's grid (:func:`dualdob.loops.noise.noise_grid`).

    ``W`` (3, n): trapezoidal weights times the accelerometer, gyro and CCD PSDs, so that
    ``var = sum_k W[0,k] |T_a|^2 + W[1,k] |T_w|^2 + W[2,k] |T_c|^2``; ``var0`` the three
    loops' variance [rad^2] and ``var_target`` the variance the search aims at [rad^2] (the
    bound less :attr:`BACKOFF_DB`; :func:`evaluate` checks the bound itself in dB).
    """

    grid: Grid
    W: np.ndarray
    var0: float
    var_target: float

    #: The search (SLSQP) aims this much below the bound [dB]: the tuner's 160-point grid
    #: differs from the 4000-point budget reported in design.json by <= 2e-4 dB (docs/tuning.md).
    #: The exact check (:func:`evaluate`) holds the bound itself, so three loops stay feasible.
    BACKOFF_DB = 1e-3
    #: The kernel quantities of the three noise transfers (over ``Den``), in the rows of ``W``.
    NUMS = ("noise_acc", "noise_gyro", "noise_ccd")

    nums: tuple[str, ...] = ("noise_acc", "noise_gyro", "noise_ccd")

    @classmethod
    def build(cls, blocks: LoopBlocks, f: np.ndarray, W: np.ndarray, increase_db: float,
              nums: tuple[str, ...] | None = None) -> "NoiseGrid":
        """``nums`` (default :attr:`NUMS`): the kernel quantities of the rows of ``W`` (the
        jitter goal adds ``Num``, the base motion's transfer ``E_dual = Num / Den``)."""
        nums = cls.NUMS if nums is None else nums
        g = Grid.build(blocks, 2 * np.pi * f)
        ng = cls(g, W, 1.0, 1.0, nums)
        var0 = ng.variance(0.0, 0.0)
        return cls(g, W, var0, var0 * 10 ** ((increase_db - cls.BACKOFF_DB) / 10), nums)

    def variance(self, cfa: Any, cfp: Any) -> float:
        """LOS variance [rad^2] of compensator responses ``cfa``, ``cfp`` on the grid."""
        t = loop_terms(self.grid, cfa, cfp)
        return float(sum(np.sum(self.W[i] * np.abs(t.get(n) / t.Den) ** 2) for i, n in enumerate(self.nums)))


@dataclass
class TuneContext:
    """Everything fixed during a tuning run: blocks, grids, spec, family.

    Attributes
    ----------
    blocks : LoopBlocks
        Nominal blocks (compensators zero); ``Ga`` is the nominal plant (the model).
    spec : TuneSpec
    family : Family
    band, wide, frf : Grid
        Blocks on the :data:`N_BAND` in-band frequencies, on a wide log grid (0.05 Hz to the fast
        Nyquist frequency) and at the measured FRF's lines (``None`` without data).
    robust : list of Grid
        The robustness set's plants (:func:`robust_grids`): the box's vertices and the latency
        plants, or (with a confidence region) the latency plants only; they carry the small-gain rows.
    noise : NoiseGrid or None
        With a finite ``--max-noise-increase-db``.
    exchange : Grid or None
        The exchange points (:mod:`dualdob.tuning.exchange`): frequencies where a dense check
        found a bound exceeded between the grid's points. They carry every row of the wide grid.
    region : list of Grid
        The confidence region's plants (:func:`dualdob.tuning.region.region_grids`), each on
        the band's points then the wide grid; every plant row is imposed on them.
    confidence : ConfidenceRegion or None
        The region they were sampled from (None: no covariance, the box is used).
    frf_var : ndarray or None
        Variance of the measured FRF lines (``E|dH|^2``), for the measured rows' noise.
    """

    blocks: LoopBlocks
    spec: TuneSpec
    family: Family
    band: Grid
    wide: Grid
    frf: Grid | None
    nyquist_hz: float
    frf_freq_hz: np.ndarray | None = None
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    robust: list[Grid] = field(default_factory=list)
    noise: NoiseGrid | None = None
    disk: Grid | None = None
    alpha_three: dict[str, float] = field(default_factory=dict)
    jitter: NoiseGrid | None = None
    exchange: Grid | None = None
    region: list[Grid] = field(default_factory=list)
    confidence: Any = None
    frf_var: np.ndarray | None = None

    @classmethod
    def build(cls, blocks: LoopBlocks, spec: TuneSpec, family: Family, nyquist_hz: float, *,
              frf_freq_hz: np.ndarray | None = None, frf_H: np.ndarray | None = None,
              n_wide: int = N_WIDE, ccd_hz: float = 100.0,
              noise_grid: tuple[np.ndarray, np.ndarray] | None = None,
              jitter_grid: tuple[np.ndarray, np.ndarray] | None = None,
              confidence: ConfidenceRegion | None = None, frf_var: np.ndarray | None = None) -> "TuneContext":
        """The grids of a run; ``noise_grid`` = ``(f, W)`` of :func:`dualdob.loops.noise.noise_grid`
        (needed when ``spec.max_noise_increase_db`` is finite); ``confidence``: the model's confidence
        region, which replaces the box of the robust set (:mod:`dualdob.tuning.region`)."""
        lo, hi = spec.band_hz
        frf = None
        if frf_freq_hz is not None and frf_H is not None and len(frf_freq_hz):
            keep = np.asarray(frf_freq_hz) > 0
            frf_freq_hz = np.asarray(frf_freq_hz, float)[keep]
            frf = Grid.build(blocks, 2 * np.pi * frf_freq_hz, np.asarray(frf_H, complex)[keep])
            frf_var = None if frf_var is None else np.asarray(frf_var, float)[keep]
        if confidence is not None and not confidence.n_plants:
            confidence = None
        region: list[Grid] = []
        if confidence is not None:
            w_reg = 2 * np.pi * np.concatenate([frequency_grid(lo, hi, N_BAND), wide_frequencies(nyquist_hz, n_wide)])
            region = region_grids(blocks, confidence, w_reg)
        fd = frequency_grid(F_WIDE_LO, 0.999 * nyquist_hz, 4000)
        alpha3 = {p: m.alpha for p, m in disk_margins(blocks.with_(Cfa=Rational.constant(0.0),
                                                                   Cfp=Rational.constant(0.0)), fd).points.items()}
        spec.disk_alpha(alpha3)  # refuses an explicit goal that three loops miss
        bounds = notch_box(theta_bounds(2 * nyquist_hz, ccd_hz), spec, 2 * nyquist_hz)

        why = model_pole_refusal(blocks.Ga_model, 2 * nyquist_hz, spec.firmware_format)
        if why is not None:   # before the search: no Cfa changes the poles of Ga~ inside CFA_GA
            raise SpecificationError.on(None, why)
        return cls(blocks=blocks, spec=spec, family=family,
                   disk=Grid.build(blocks, 2 * np.pi * frequency_grid(F_DISK_LO, 0.999 * nyquist_hz, N_DISK)),
                   alpha_three=alpha3,
                   band=Grid.build(blocks, 2 * np.pi * frequency_grid(lo, hi, N_BAND)),
                   wide=Grid.build(blocks, 2 * np.pi * wide_frequencies(nyquist_hz, n_wide)),
                   frf=frf, nyquist_hz=nyquist_hz, frf_freq_hz=frf_freq_hz,
                   bounds=bounds, robust=robust_grids(blocks, spec, ccd_hz, box=confidence is None),
                   region=region, confidence=confidence, frf_var=frf_var,
                   noise=NoiseGrid.build(blocks, *noise_grid, spec.max_noise_increase_db)
                   if noise_grid is not None and np.isfinite(spec.max_noise_increase_db) else None,
                   jitter=NoiseGrid.build(blocks, *jitter_grid, np.inf, nums=JITTER_NUMS)
                   if jitter_grid is not None else None)

    def with_family(self, family: Family) -> "TuneContext":
        """The same grids and specification for another family."""
        return replace(self, family=family)

    def with_exchange(self, f_hz: np.ndarray) -> "TuneContext":
        """The same context with the exchange points ``f_hz`` [Hz] (they replace any earlier set).

        Examples
        --------
        >>> from dualdob.platform import load_platform
        >>> from dualdob.tuning.run import context_for
        >>> ctx = context_for(load_platform(), TuneSpec(family="paper"))
        >>> len(ctx.with_exchange(np.array([5.4, 6.6])).goals.f_hz) - len(ctx.goals.f_hz)
        2
        """
        f = np.unique(np.asarray(f_hz, float))
        return replace(self, exchange=Grid.build(self.blocks, 2 * np.pi * f) if f.size else None)

    @property
    def exchange_hz(self) -> np.ndarray:
        """The exchange points [Hz] (empty without them)."""
        return np.zeros(0) if self.exchange is None else self.exchange.f_hz

    def without_region(self) -> "TuneContext":
        """The same context without the confidence region's plants (the nominal rows only; the
        region itself is kept for the promise table)."""
        return replace(self, region=[])

    def with_spec(self, spec: TuneSpec) -> "TuneContext":
        """The same grids for another specification (its band must be the same)."""
        return replace(self, spec=spec)

    @cached_property
    def goals(self) -> GoalSet:
        """Every goal of the run on one stacked grid (:func:`build_goals`)."""
        return build_goals(self)

    @property
    def f_band(self) -> np.ndarray:
        return self.band.f_hz

    @property
    def f_wide(self) -> np.ndarray:
        return self.wide.f_hz


def notch_box(bounds: dict[str, tuple[float, float]], spec: TuneSpec, fast_hz: float) -> dict[str, tuple[float, float]]:
    """The search box with the notch frequency's lower edge from the band and the rates.

    ``f_fa >= max(band_lo, f_fmt)``: the band's lower edge (a notch below the band only widens
    the region where ``|1 - Ga~ Cfa| > 1`` into it, DESIGN.md §4), and ``f_fmt`` the
    lowest notch whose pole pair the firmware format realises at the fast rate
    (:func:`dualdob.firmware.realisability.min_notch_hz`: 8.1 Hz for cmsis-f32 at 5 kHz, 4.6 Hz
    for q31, 57 Hz for q15 with the default band and box; ``delta-f32`` and ``none`` drop it).
    """
    lo, hi = bounds["f_fa_hz"]
    edge = spec.band_hz[0]
    edge = max(edge, min_notch_hz(float(fast_hz), spec.firmware_format, min(edge, 0.5), float(hi)))
    if edge >= hi:
        raise OptionError(None, f"{{firmware_format}} {spec.firmware_format}: no notch frequency up to the search box's "
                          f"top {hi:g} Hz is realisable at {fast_hz:g} Hz; choose {{firmware_format}} delta-f32 or q31")
    out = dict(bounds)
    out["f_fa_hz"] = (float(edge), float(hi))
    return out


def wide_frequencies(nyquist_hz: float, n: int = N_WIDE) -> np.ndarray:
    """The wide grid [Hz]: ``n`` log-spaced points from 0.05 Hz to just below the fast Nyquist frequency."""
    return frequency_grid(F_WIDE_LO, 0.999 * nyquist_hz, n)


def robust_grids(blocks: LoopBlocks, spec: TuneSpec, ccd_hz: float, n: int = 32, *, box: bool = True) -> list[Grid]:
    """Plants of the robustness set on which the small-gain rows are also imposed.

    ``box=False`` (a model with a covariance, whose confidence region replaces the box,
    :mod:`dualdob.tuning.region`): the latency plants only.

    The 8 vertices of ``Ka (1 +- robust_ka)``, ``wn (1 +- robust_wn)``, ``xi (1 +- robust_xi)``,
    each with the CCD latency ``+robust_latency_frames``, plus the nominal plant with
    ``-+robust_latency_frames``; 32 log-spaced frequencies from 0.5 Hz to 200 Hz. ``Ka`` scales
    the model's gain and every resonant pole pair of the model moves by ``wn``, ``xi`` in its
    unit-DC factor ``s^2/wn^2 + 2 xi s/wn + 1`` (:func:`perturbed_ga`): for the paper's form
    that is ``Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))`` at the moved values; for a
    ``modes`` structure its resonances move and its anti-resonances stay. With the three-loop
    system of each such plant stable, the two small-gain bounds certify its stability with the
    observers (DESIGN.md §2); this is what keeps the Monte-Carlo set stable.
    """
    if spec.robust_ka == spec.robust_wn == spec.robust_xi == 0 and spec.robust_latency_frames == 0:
        return []
    w = 2 * np.pi * frequency_grid(0.5, 200.0, n)
    s = 1j * w
    dT = spec.robust_latency_frames / ccd_hz
    out = []
    G0 = blocks.Ga_model.freqresp(w)
    if not _resonant_pairs(blocks.Ga_model):
        return []

    def ga(Ka: float, wn: float, xi: float) -> np.ndarray:
        return perturbed_ga(blocks.Ga_model, G0, s, Ka, wn, xi) * np.exp(-s * blocks.plant_dead_time_s)

    for a in (-1, 1) if box else ():
        for b in (-1, 1):
            for c in (-1, 1):
                H = ga(a * spec.robust_ka, b * spec.robust_wn, c * spec.robust_xi)
                out.append(Grid.build(blocks.with_(delay_s=blocks.delay_s + dT), w, H))
    H0 = ga(0.0, 0.0, 0.0)
    for sgn in (-1, 1):
        if dT > 0:
            out.append(Grid.build(blocks.with_(delay_s=max(blocks.delay_s + sgn * dT, 0.0)), w, H0))
    return out


def _resonant_pairs(g: Rational) -> list[complex]:
    """The poles of ``g`` in the upper half plane (one of each complex pair)."""
    return [z for z in g.poles() if z.imag > 1e-9 * max(1.0, abs(z))]


def perturbed_ga(g: Rational, G0: np.ndarray, s: np.ndarray, dk: float, dwn: float, dxi: float) -> np.ndarray:
    """``(1 + dk) G0`` with every resonant pole pair of ``g`` moved to ``wn (1 + dwn)``, ``xi (1 + dxi)``.

    ``G0`` is ``g`` at ``s``; each pair's unit-DC factor ``Q = s^2/wn^2 + 2 xi s/wn + 1`` is
    replaced: ``G = (1 + dk) G0 Q_old / Q_new``.

    Examples
    --------
    >>> g = Rational(np.array([2.0, 0.0, 0.0]), np.polymul([1 / 40.0**2, 2 * 0.3 / 40, 1.0], [1e-3, 1.0]))
    >>> s = np.array([5j]); G = perturbed_ga(g, g(s), s, 0.1, 0.05, -0.1)
    >>> w2, x2 = 40 * 1.05, 0.3 * 0.9
    >>> bool(np.allclose(G, 2.2 * s**2 / ((s**2 / w2**2 + 2 * x2 * s / w2 + 1) * (1e-3 * s + 1))))
    True
    """
    G = (1.0 + dk) * np.asarray(G0, complex)
    for z in _resonant_pairs(g):
        wn, xi = abs(z), -z.real / abs(z)
        w2, x2 = wn * (1 + dwn), xi * (1 + dxi)
        G = G * (s**2 / wn**2 + 2 * xi * s / wn + 1) / (s**2 / w2**2 + 2 * x2 * s / w2 + 1)
    return G


def _attainable(G: Grid, sp: TuneSpec) -> np.ndarray:
    """Where ``|1 - Ga~ Cfa| <= limit`` is attainable: ``Re Ga~ >= 0`` and at most the band top (DESIGN.md §4)."""
    return (G.Gam.real >= 0) & in_band(G.f_hz, (0.0, sp.band_hz[1]))


def plant_rows(ctx: TuneContext, G: Grid, band: np.ndarray, wide: np.ndarray, disk: np.ndarray,
               constraint: Callable[[str], Constraint], *, disk_backoff: float = 1.0,
               depth: np.ndarray | None = None, depth_backoff_db: float = 0.0) -> list[RowFamily]:
    """The performance and margin rows (:data:`dualdob.constraints.PLANT_ROWS`) of one plant set on ``G``.

    Parameters
    ----------
    ctx : TuneContext
        The specification and the three loops' disk margins.
    G : Grid
        The (stacked) grid the points index; its ``Ga`` is the plant (model, measured lines or a
        region plant), ``Gam`` the model the observers use.
    band, wide, disk : ndarray of int
        Points of ``G``: the cost's band points, the wide grid's (split into in band and out of
        band by frequency) and the disk-margin rows' points.
    constraint : callable
        Base constraint id to the :class:`Constraint` the rows report as (the model's own, or the
        confidence region's, :func:`dualdob.constraints.on_region`).
    disk_backoff : float
        The disk rows are held at ``disk_backoff / alpha``.
    depth : ndarray of int, optional
        Points of the depth floor (default ``band``).
    depth_backoff_db : float
        The depth floor is held at ``max_inband_depth_db - depth_backoff_db`` [dB].

    Returns
    -------
    list of RowFamily
        In the order of :data:`dualdob.constraints.PLANT_ROWS` (rows with no points left out).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.tuning.run import context_for
    >>> ctx = context_for(load_platform(), TuneSpec())
    >>> n = len(ctx.band.w)
    >>> G = Grid.concat([ctx.band, ctx.wide])
    >>> rows = plant_rows(ctx, G, np.arange(n), np.arange(n, len(G.w)), np.arange(n, len(G.w)), lambda k: C[k])
    >>> [r.id for r in rows][:3]
    ['inband_excess', 'inband_depth', 'out_band_tol']
    """
    sp = ctx.spec
    R = RowFamily.make
    c = constraint
    f = G.f_hz
    aP3 = np.abs(G.P3)
    inb = in_band(f[wide], sp.band_hz)
    inb_pts = np.concatenate([band, wide[inb]])
    wb = np.concatenate([wide, band])
    sgb = 1.0 - sp.small_gain_margin
    dep = band if depth is None else depth
    rows = [R(c("inband_excess"), "Num", "Den", inb_pts, aP3[inb_pts], sp.max_inband_excess_db)]
    if np.isfinite(sp.max_inband_depth_db):
        rows.append(R(c("inband_depth"), "Den", "Num", dep, 1 / aP3[dep], sp.max_inband_depth_db - depth_backoff_db))
    rows.append(R(c("out_band_tol"), "Num", "Den", wide[~inb], aP3[wide[~inb]], sp.out_band_tol_db))
    rows.append(R(c("peak"), "Num", "Den", wb, 1.0, sp.peak_db))
    rows.append(R(c("small_gain_cfp_model"), "sg_p", "P0", wide, 1.0, sgb))
    rows.append(R(c("small_gain_cfa_model"), "sg_a", "one", wide, 1 / aP3[wide], sgb))
    acc_lim = sp.acc_dob_limit if np.isfinite(sp.acc_dob_limit) else np.inf
    rows.append(R(c("acc_dob_attainable"), "Da", "one", wb[_attainable(G, sp)[wb]], 1.0, acc_lim))
    # fallback modes: the acceleration observer alone (Cfp = 0) no worse than three loops in band by
    # more than --acc-only-excess-db: |E_acc / E_0| = |Da| |P3| / |P0|; and the position observer
    # alone (Cfa = 0) certified stable by its small-gain ratio over P3
    acc_only = sp.acc_only_excess_db
    rows.append(R(c("acc_only_excess"), "Da", "P0", inb_pts, aP3[inb_pts], acc_only if np.isfinite(acc_only) else np.inf,
                  imposed=bool(np.isfinite(acc_only))))
    rows.append(R(c("small_gain_cfp_cfa_off"), "sg_p0", "P3", wide, 1.0, sgb))
    # disk margins at the three break points: |S - 1/2| = |dm_p| / |Den| <= 1 / alpha_p
    if ctx.alpha_three and disk.size:
        for p_, a in sp.disk_alpha(ctx.alpha_three).items():
            rows.append(R(c(f"disk_margin_{p_}"), f"dm_{p_}", "Den", disk, 1.0, disk_backoff / a if a > 0 else np.inf,
                          imposed=bool(a > 0)))
    return [r for r in rows if r.pts.size]


def _after(rows: list[RowFamily], *ids: str) -> int:
    """The position just after the first of ``ids`` present in ``rows`` (a row with no points is left
    out of its set, e.g. the attainable region on a grid wholly beyond it), else the end."""
    have = [r.id for r in rows]
    for i in ids:
        if i in have:
            return 1 + have.index(i)
    return len(rows)


def build_goals(ctx: TuneContext, wide: Grid | None = None) -> GoalSet:
    """The goal set of ``ctx`` (``wide`` replaces the wide grid and the exchange points, e.g. for
    :func:`dense_check`; the exchange points carry the wide grid's rows).

    Rows (see the module docstring for what each means):

    * rejection ``|E_dual/E_0|`` (``Num/Den`` scaled by ``|P3|``): the in-band excess on the
      band and the wide grid's in-band points, the out-of-band tolerance on the rest, and the
      depth floor on the band (``Den/Num`` scaled by ``1/|P3|``);
    * the peak of ``|E_dual|`` on the wide and band grids;
    * the small-gain ratios ``|Cfp Q| / |P0|`` and ``|(Ga - Ga~) Cfa| / |P3|`` on the wide
      grid (model), the FRF lines and the robust set;
    * ``|1 - Ga~ Cfa|`` where attainable (``Re Ga~ >= 0`` and at most the band top, DESIGN.md
      §4; far above the band ``|1 - Ga~ Cfa|`` tends to 1 from above for any strictly proper
      ``Cfa`` and the out-of-band tolerance governs), reported elsewhere;
    * with ``--max-noise-increase-db``, the white-noise LOS variance (an integral goal).
    """
    sp = ctx.spec
    wide = ctx.wide if wide is None else wide
    parts: list[tuple[str, Grid]] = [("band", ctx.band), ("wide", wide)]
    if ctx.exchange is not None and wide is ctx.wide:   # the dense check replaces the wide grid and these
        parts.append(("exchange", ctx.exchange))
    if ctx.frf is not None:
        parts.append(("frf", ctx.frf))
    parts += [("robust", g) for g in ctx.robust]
    if ctx.noise is not None:
        parts.append(("noise", ctx.noise.grid))
    if ctx.disk is not None:
        parts.append(("disk", ctx.disk))
    if ctx.jitter is not None:
        parts.append(("jitter", ctx.jitter.grid))
    parts += [("region", g) for g in ctx.region]
    G, seg = GoalSet.stack(parts)
    f = G.f_hz
    idx = np.arange(len(f))
    band = idx[seg["band"]]
    wid = np.concatenate([idx[seg[k]] for k in ("wide", "exchange") if k in seg])
    R = RowFamily.make
    dpts = np.concatenate([idx[seg["disk"]], wid]) if "disk" in seg else np.zeros(0, int)
    # on the tuning grid the disk-margin rows aim DISK_BACKOFF below the bound (a peak between the
    # grid's points rose 2.8e-4 above it on the reference); the dense check holds the bound itself
    back = 1.0 - DISK_BACKOFF if wide is ctx.wide else 1.0
    dback = DEPTH_BACKOFF_DB if wide is ctx.wide and ctx.region else 0.0
    rows = plant_rows(ctx, G, band, wid, dpts, lambda k: C[k], disk_backoff=back, depth_backoff_db=dback)
    # the measured FRF and the robust set carry the small-gain rows (DESIGN.md §2), after the model's
    sg_sets = []
    if "frf" in seg:
        sg_sets.append(("frf", idx[seg["frf"]], 1.0 - sp.small_gain_margin))
    if "robust" in seg:
        sg_sets.append(("robust", idx[seg["robust"]], 1.0 - sp.robust_margin))
    aP3 = np.abs(G.P3)
    at = _after(rows, "small_gain_cfa_model")
    rows[at:at] = [R(small_gain(c, where), num, den, pts, sc(pts), b) for where, pts, b in sg_sets
                   for c, num, den, sc in (("cfp", "sg_p", "P0", lambda p: 1.0), ("cfa", "sg_a", "one", lambda p: 1 / aP3[p]))]
    # |1 - Ga~ Cfa| where it cannot hold (reported, DESIGN.md §4), after the attainable region's row
    wb = np.concatenate([wid, band])
    un = wb[~_attainable(G, sp)[wb]]
    at = _after(rows, "acc_dob_attainable", "small_gain_cfa_model")
    rows.insert(at, R(C["acc_dob_unattainable"], "Da", "one", un, 1.0, np.inf, imposed=False))
    if "region" in seg:   # every row on the confidence region's plants (tuning/region.py)
        n_per, nb = len(ctx.region[0].w), len(ctx.band.w)
        pts = idx[seg["region"]].reshape(len(ctx.region), n_per)
        rb, rw = pts[:, :nb:REGION_BAND_STEP].ravel(), pts[:, nb:].ravel()
        rows += plant_rows(ctx, G, rb, rw, np.concatenate([rw, rb]), on_region, disk_backoff=back,
                           depth=pts[:, :nb:REGION_DEPTH_STEP].ravel(), depth_backoff_db=dback)
    integrals = []
    if ctx.noise is not None:
        ng = ctx.noise
        integrals.append(IntegralGoal(C["noise_increase"], NoiseGrid.NUMS, "Den", idx[seg["noise"]], ng.W, ng.var0,
                                      sp.max_noise_increase_db, ng.var_target))
    objective = None
    if ctx.jitter is not None:
        jg = ctx.jitter
        jit = IntegralGoal(C["jitter"], jg.nums, "Den", idx[seg["jitter"]], jg.W, jg.var0, np.inf, jg.var0)
        integrals.append(jit)
        if sp.objective == "jitter":
            objective = IntegralObjective(jit)
    if objective is not None:
        return GoalSet(G, seg, rows, integrals, BandAverage(band, aP3[band]), f, objective)
    return GoalSet(G, seg, rows, integrals, BandAverage(band, aP3[band]), f)


@dataclass
class Evaluation:
    """Exact values of the cost and of every constraint for one design (from the loop algebra).

    ``values[name] = {"value", "limit", "margin", "freq_hz"}``: the worst value of each
    constraint in its own unit (dB for the rejection bounds, ratios otherwise) and
    ``margin = limit - value`` (>= 0 when satisfied).
    """

    cost_db: float
    worst_inband_db: float
    worst_inband_hz: float
    values: dict[str, dict[str, float]]
    feasible: bool
    violation: float
    band_average_db: float = float("nan")


def evaluate_goals(goals: GoalSet, fam: Family, th: Theta, x: np.ndarray, y: np.ndarray, *,
                   slack: float = 1e-6) -> Evaluation:
    """Exact cost and goal values of ``(theta, x, y)`` on ``goals``."""
    t = goals.point(fam, th, x, y).terms
    imp = goals.band.values_db(t)
    fb = goals.f_hz[goals.band.pts]
    iw = int(np.argmax(imp))
    res: dict[str, dict[str, Any]] = {}
    for r in goals.rows:
        if not r.pts.size:
            continue
        v = r.value(t)
        i = int(np.argmax(v))
        f = float(goals.f_hz[r.pts[i]])
        if not r.imposed:
            fr = goals.f_hz[r.pts]
            res[r.id] = {"value": float(v[i]), "limit": None, "margin": None, "freq_hz": f,
                           "region_hz": [float(fr.min()), float(fr.max())]}
            continue
        lim = float(r.limit[i])
        res[r.id] = {"value": float(v[i]), "limit": lim, "margin": float(lim - v[i]), "freq_hz": f}
    for q in goals.integrals:
        var = q.variance(t)
        val = float(10 * np.log10(var / q.reference)) if var > 0 else -np.inf
        lim = q.limit_db if np.isfinite(q.limit_db) else None   # an unimposed integral (the jitter) is reported only
        res[q.id] = {"value": val, "limit": lim, "margin": None if lim is None else float(lim - val), "freq_hz": None,
                       "rms_urad": float(np.sqrt(var) * 1e6)}
    viol = max([0.0] + [-(v["margin"]) for v in res.values() if v.get("margin") is not None
                        and np.isfinite(v["margin"])])
    cost = float(np.mean(imp)) if goals.objective is goals.band else goals.objective.value(t)
    return Evaluation(cost_db=cost, worst_inband_db=float(imp[iw]), worst_inband_hz=float(fb[iw]),
                      values=res, feasible=bool(viol <= slack), violation=float(viol), band_average_db=float(np.mean(imp)))


def evaluate(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, *, slack: float = 1e-6) -> Evaluation:
    """Exact cost and constraint values of ``(theta, x, y)`` on the context's grids.

    Examples
    --------
    >>> import numpy as np
    >>> from dualdob.platform import load_platform
    >>> from dualdob.tuning.run import context_for
    >>> ctx = context_for(load_platform(), TuneSpec(family="paper"))
    >>> ev = evaluate(ctx, Theta(40.0, 1.0, 0.02), np.zeros(1), np.zeros(1))   # three loops
    >>> round(ev.cost_db, 12), ev.feasible
    (0.0, True)
    """
    return evaluate_goals(ctx.goals, ctx.family, th, x, y, slack=slack)


#: A bound counts as exceeded between the grid's points when a dense check finds it beyond its limit
#: by more than this: in dB for a dB row, as a fraction of the limit for a ratio row (1e-3 dB is
#: 1.2e-4 in amplitude, a tenth of what the reports print at 0.01 dB). It is the one tolerance of
#: the dense check's ``exceeded`` list (design.json, the printout, the report), of the exchange
#: loop's stop (:mod:`dualdob.tuning.exchange`) and of its refusal: what is reported as held is
#: what the loop achieved, and a design the loop leaves beyond it is refused.
DENSE_TOLERANCE = 1e-3
#: Points of the dense check (log-spaced, 0.05 Hz to the fast Nyquist frequency).
N_DENSE = 20000


def excess(value: np.ndarray, limit: np.ndarray, unit: str) -> np.ndarray:
    """How far ``value`` is beyond ``limit``, in the units of :data:`DENSE_TOLERANCE`: ``value - limit``
    for a dB row, ``(value - limit) / limit`` for a ratio row (negative: within the limit).

    Examples
    --------
    >>> round(float(excess(np.array(0.5016), np.array(0.5), "dB")), 6), round(float(excess(np.array(0.84), np.array(0.8), "1")), 6)
    (0.0016, 0.05)
    """
    value, limit = np.asarray(value, float), np.asarray(limit, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = value - limit if unit == "dB" else (value - limit) / np.abs(limit)
    return np.where(np.isfinite(limit), out, -np.inf)


def dense_goals(ctx: TuneContext, f_hz: np.ndarray) -> GoalSet:
    """The goal set of ``ctx`` with the wide grid (and the exchange points) replaced by ``f_hz`` [Hz]."""
    return build_goals(ctx, wide=Grid.build(ctx.blocks, 2 * np.pi * np.asarray(f_hz, float)))


def dense_check(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, n: int = N_DENSE) -> dict[str, Any]:
    """Every constraint of ``(theta, x, y)`` re-evaluated with the wide grid replaced by ``n``
    log-spaced points (0.05 Hz to the fast Nyquist frequency; the band is covered by them too).

    The tuner imposes the pointwise bounds on its grids (200 band + 120 wide points, and the
    exchange points its exchange loop adds); this says what they reach between them.

    Returns
    -------
    dict
        ``{"points": n, "values": {name: {value, limit, margin, freq_hz}}, "exceeded": [name, ...],
        "tolerance": DENSE_TOLERANCE}`` (``exceeded``: beyond the limit by more than
        :data:`DENSE_TOLERANCE`, in the row's unit as :func:`excess` defines it).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> from dualdob.tuning.run import context_for
    >>> ctx = context_for(load_platform(), TuneSpec(family="paper"))
    >>> dc = dense_check(ctx, Theta(40.0, 1.0, 0.02), np.zeros(1), np.zeros(1), n=2000)   # three loops
    >>> dc["exceeded"], dc["tolerance"]
    ([], 0.001)
    """
    goals = dense_goals(ctx, wide_frequencies(ctx.nyquist_hz, n))
    ev = evaluate_goals(goals, ctx.family, th, x, y)
    t = goals.point(ctx.family, th, x, y).terms
    worst: dict[str, float] = {}
    for r in goals.rows:
        if r.active and r.pts.size:
            e = float(np.max(excess(r.value(t), r.limit, r.unit)))
            worst[r.id] = max(worst.get(r.id, -np.inf), e)
    exceeded = [k for k in ev.values if worst.get(k, -np.inf) > DENSE_TOLERANCE]
    return {"points": int(n), "values": ev.values, "exceeded": exceeded, "tolerance": DENSE_TOLERANCE}
