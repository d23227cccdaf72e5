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
* optionally the white-noise line-of-sight RMS (:mod:`dualdob.tuning.noise`, 10 s record) no
  more than ``--max-noise-increase-db`` above the three loops' (off by default; the value is
  always reported). It is imposed in the SLSQP refinement and in every exact check (an MM
  step that breaks it is refused), not inside the cone programs;
* nominal stability, checked after solving (:func:`dualdob.tuning.optimize.check_stability`).

Every constraint is a *ratio row* ``|N(z)| <= b |M(z)|`` with ``N``, ``M`` affine in the block
of linear variables ``z`` being optimised (``x`` of Cfa with Cfp fixed, or ``y`` of Cfp with
Cfa fixed; a plain magnitude bound has a constant ``M``). The inner convex approximation
``|M| >= Re(M conj(M_k)) / |M_k|`` (tight at the current point ``M_k``) makes each row a
second-order cone whose feasible set lies inside the true one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualdob.errors import SpecificationError
from dualdob.platform import Platform

from .families import Family, Theta, theta_bounds
from .loops import LoopBlocks

__all__ = ["TuneSpec", "TuneContext", "AffineRows", "block_rows", "evaluate", "Evaluation",
           "REPORT_FREQS_HZ", "N_BAND", "NoiseGrid", "noise_terms", "dense_check"]

#: Frequencies of the predicted-rejection table of design.json [Hz].
REPORT_FREQS_HZ = (1.0, 2.0, 3.0, 5.0, 10.0, 15.0, 20.0)
#: Number of log-spaced in-band frequencies of the cost.
N_BAND = 200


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

    def relaxed(self, **kw: Any) -> "TuneSpec":
        from dataclasses import replace
        return replace(self, **kw)

    def validate(self, platform: Platform) -> None:
        """Refuse contradictory or meaningless options (one line naming the option).

        Raises
        ------
        SpecificationError
        """
        lo, hi = self.band_hz
        nyq = platform.rates.fast_hz / 2
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0:
            raise SpecificationError(f"--band: frequencies must be positive and finite, got {lo:g}-{hi:g} Hz")
        if hi <= lo:
            raise SpecificationError(f"--band: {lo:g}-{hi:g} Hz is reversed or empty; give LOW-HIGH, e.g. 1-20Hz")
        if hi >= nyq:
            raise SpecificationError(f"--band: upper edge {hi:g} Hz is beyond the fast loop's Nyquist frequency "
                                     f"{nyq:g} Hz; choose a band below it")
        if self.family not in ("paper", "fixed-order"):
            raise SpecificationError(f"--family: unknown family {self.family!r}; choose paper or fixed-order")
        if self.family == "paper" and self.order is not None:
            raise SpecificationError("--order: the paper family has a fixed order; use --family fixed-order --order N")
        if self.order is not None and not (2 <= self.order <= 6):
            raise SpecificationError(f"--order: {self.order} is outside 2..6")
        if not (0.0 <= self.small_gain_margin < 1.0):
            raise SpecificationError(f"--small-gain-margin: {self.small_gain_margin:g} must lie in [0, 1) "
                                     "(the ratios are kept <= 1 - margin)")
        if np.isnan(self.max_noise_increase_db) or self.max_noise_increase_db < 0:
            raise SpecificationError(f"--max-noise-increase-db: {self.max_noise_increase_db:g} must be >= 0 dB or 'inf' "
                                     "(off): the search starts from three loops, which sit at 0 dB")
        if not (np.isfinite(self.coef_bound) and self.coef_bound > 0):
            raise SpecificationError(f"--coef-bound: {self.coef_bound:g} must be a positive number")
        if np.isfinite(self.max_noise_increase_db):
            nz = platform.noise
            if nz.accel_noise_density == 0 and nz.gyro_arw == 0 and nz.ccd_noise_rms == 0:
                raise SpecificationError("--max-noise-increase-db: the platform's sensors have no white noise "
                                         "(noise levels all zero); drop the option or set [noise] in the platform file")
        if not (0.0 <= self.robust_margin < 1.0):
            raise SpecificationError(f"--robust-margin: {self.robust_margin:g} must lie in [0, 1) "
                                     "(the robust-set ratios are kept <= 1 - margin)")
        if not self.acc_dob_limit > 0:
            raise SpecificationError(f"--acc-dob-limit: {self.acc_dob_limit:g} must be > 0")
        if self.peak_db < 0.0:
            raise SpecificationError(f"--peak-db: {self.peak_db:g} dB contradicts the physics: |E_dual| -> 1 (0 dB) "
                                     "at high frequency, so the peak bound must be >= 0 dB")
        if self.max_inband_excess_db < -60 or self.out_band_tol_db < 0.0:
            raise SpecificationError("--out-band-tol-db: must be >= 0 dB (E_dual = E_0 far outside the band); "
                                     "--max-inband-excess-db must be > -60 dB")
        for name, v in (("--robust-ka", self.robust_ka), ("--robust-wn", self.robust_wn), ("--robust-xi", self.robust_xi)):
            if not (0.0 <= v < 0.9):
                raise SpecificationError(f"{name}: relative half-width {v:g} must lie in [0, 0.9)")
        if not (0 <= self.robust_latency_frames <= 5):
            raise SpecificationError(f"--robust-latency: {self.robust_latency_frames} frames must lie in 0..5")
        if not self.max_inband_depth_db > 0:
            raise SpecificationError(f"--max-inband-depth-db: {self.max_inband_depth_db:g} must be > 0 dB")
        for name, v in (("--max-inband-excess-db", self.max_inband_excess_db), ("--out-band-tol-db", self.out_band_tol_db),
                        ("--peak-db", self.peak_db)):
            if not np.isfinite(v):
                raise SpecificationError(f"{name}: must be a finite number of dB")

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
                else self.max_noise_increase_db, "coef_bound": self.coef_bound}


@dataclass
class _Grid:
    """Block responses at one frequency grid."""

    w: np.ndarray
    Ga: np.ndarray
    Gam: np.ndarray
    Gpm: np.ndarray
    Cp: np.ndarray
    D: np.ndarray
    Dm: np.ndarray
    A0: np.ndarray
    B: np.ndarray
    P3: np.ndarray
    Ca: np.ndarray

    @classmethod
    def build(cls, blocks: LoopBlocks, w: np.ndarray, Ga_frf: np.ndarray | None = None) -> "_Grid":
        s = 1j * w
        Ga = blocks.Ga(s) * np.exp(-s * blocks.plant_delay_s) if Ga_frf is None else np.asarray(Ga_frf, complex)
        Ca, Cv, Cp = blocks.Ca(s), blocks.Cv(s), blocks.Cp(s)
        D = np.exp(-s * blocks.delay_s)
        GaCa = Ga * Ca
        A0 = 1.0 + GaCa + GaCa * Cv / s
        B = GaCa * Cv / s ** 2
        return cls(w=w, Ga=Ga, Gam=blocks.Ga_model(s), Gpm=blocks.Gp_model(s), Cp=Cp, D=D,
                   Dm=np.exp(-s * blocks.model_delay_s), A0=A0, B=B, P3=A0 + Cp * D * B, Ca=Ca)


@dataclass
class NoiseGrid:
    """The white-noise budget on the tuner's grid (:func:`dualdob.tuning.noise.noise_grid`).

    ``W`` (3, n): trapezoidal weights times the accelerometer, gyro and CCD PSDs, so that
    ``var = sum_k W[0,k] |T_a|^2 + W[1,k] |T_w|^2 + W[2,k] |T_c|^2``; ``var0`` the three
    loops' variance [rad^2] and ``var_target`` the variance the search aims at [rad^2] (the
    bound less :attr:`BACKOFF_DB`; :func:`evaluate` checks the bound itself in dB).
    """

    grid: _Grid
    W: np.ndarray
    var0: float
    var_target: float

    #: The search (SLSQP) aims this much below the bound [dB]: the tuner's 160-point grid
    #: differs from the 4000-point budget reported in design.json by <= 2e-4 dB (measured).
    #: The exact check (:func:`evaluate`) holds the bound itself, so three loops stay feasible.
    BACKOFF_DB = 1e-3

    @classmethod
    def build(cls, blocks: LoopBlocks, f: np.ndarray, W: np.ndarray, increase_db: float) -> "NoiseGrid":
        g = _Grid.build(blocks, 2 * np.pi * f)
        var0 = float(np.sum(W * noise_terms(g, 0.0, 0.0)))
        return cls(g, W, var0, var0 * 10 ** ((increase_db - cls.BACKOFF_DB) / 10))

    def variance(self, cfa: np.ndarray, cfp: np.ndarray) -> float:
        return float(np.sum(self.W * noise_terms(self.grid, cfa, cfp)))


def noise_terms(g: _Grid, cfa: Any, cfp: Any) -> np.ndarray:
    """``|T_a|^2, |T_w|^2, |T_c|^2`` on grid ``g`` for the compensator responses ``cfa, cfp``
    (the loop algebra's noise transfers, :func:`dualdob.tuning.loops.loop_response`)."""
    s = 1j * g.w
    A = g.A0 + (g.Ga - g.Gam) * cfa
    Dp = 1 - g.Gpm * cfp * g.Dm
    DB = g.D * g.B
    Den = A * Dp + (g.Cp + cfp) * DB
    return np.stack([np.abs(g.Ga * (g.Ca + cfa) * Dp / (s ** 2 * Den)) ** 2, np.abs(g.B * Dp / Den) ** 2,
                     np.abs((g.Cp + cfp) * g.B / Den) ** 2])


@dataclass
class TuneContext:
    """Everything fixed during a tuning run: blocks, grids, spec, family.

    Attributes
    ----------
    blocks : LoopBlocks
        Nominal blocks (compensators zero); ``Ga`` is the nominal plant (the model).
    spec : TuneSpec
    family : Family
    band, wide, frf : _Grid
        Responses on the 200 in-band frequencies, on a wide log grid (0.05 Hz to the fast
        Nyquist frequency) and at the measured FRF's lines (``None`` without data).
    """

    blocks: LoopBlocks
    spec: TuneSpec
    family: Family
    band: _Grid
    wide: _Grid
    frf: _Grid | None
    nyquist_hz: float
    frf_freq_hz: np.ndarray | None = None
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    robust: list[_Grid] = field(default_factory=list)
    noise: NoiseGrid | None = None

    @classmethod
    def build(cls, blocks: LoopBlocks, spec: TuneSpec, family: Family, nyquist_hz: float, *,
              frf_freq_hz: np.ndarray | None = None, frf_H: np.ndarray | None = None,
              n_wide: int = 120, ccd_hz: float = 100.0,
              noise_grid: tuple[np.ndarray, np.ndarray] | None = None) -> "TuneContext":
        """The grids of a run; ``noise_grid`` = ``(f, W)`` of :func:`dualdob.tuning.noise.noise_grid`
        (needed when ``spec.max_noise_increase_db`` is finite)."""
        lo, hi = spec.band_hz
        wb = 2 * np.pi * np.logspace(np.log10(lo), np.log10(hi), N_BAND)
        fw = np.logspace(np.log10(0.05), np.log10(0.999 * nyquist_hz), n_wide)
        ww = 2 * np.pi * fw
        frf = None
        if frf_freq_hz is not None and frf_H is not None and len(frf_freq_hz):
            keep = np.asarray(frf_freq_hz) > 0
            frf_freq_hz = np.asarray(frf_freq_hz, float)[keep]
            frf = _Grid.build(blocks, 2 * np.pi * frf_freq_hz, np.asarray(frf_H, complex)[keep])
        robust = _robust_grids(blocks, spec, ccd_hz)
        return cls(blocks=blocks, spec=spec, family=family, band=_Grid.build(blocks, wb), robust=robust,
                   wide=_Grid.build(blocks, ww), frf=frf, nyquist_hz=nyquist_hz, frf_freq_hz=frf_freq_hz,
                   bounds=theta_bounds(2 * nyquist_hz, ccd_hz),
                   noise=NoiseGrid.build(blocks, *noise_grid, spec.max_noise_increase_db)
                   if noise_grid is not None and np.isfinite(spec.max_noise_increase_db) else None)

    @property
    def f_band(self) -> np.ndarray:
        return self.band.w / (2 * np.pi)

    @property
    def f_wide(self) -> np.ndarray:
        return self.wide.w / (2 * np.pi)


def _robust_grids(blocks: LoopBlocks, spec: TuneSpec, ccd_hz: float, n: int = 32) -> list[_Grid]:
    """Plants of the robustness set on which the small-gain rows are also imposed.

    The 8 vertices of ``Ka (1 +- robust_ka)``, ``wn (1 +- robust_wn)``, ``xi (1 +- robust_xi)``
    (the model in the paper's form, :func:`ga_form_params`), each with the CCD latency
    ``+robust_latency_frames``, plus the nominal plant with ``-+robust_latency_frames``;
    32 log-spaced frequencies from 0.5 Hz to 200 Hz. With the three-loop system of each such
    plant stable, the two small-gain bounds certify its stability with the observers
    (DESIGN.md §2); this is what keeps the Monte-Carlo set stable.
    """
    from .families import ga_form_params

    if spec.robust_ka == spec.robust_wn == spec.robust_xi == 0 and spec.robust_latency_frames == 0:
        return []
    try:
        f0 = ga_form_params(blocks.Ga_model)
    except ValueError:
        return []
    w = 2 * np.pi * np.geomspace(0.5, 200.0, n)
    s = 1j * w
    dT = spec.robust_latency_frames / ccd_hz
    out = []

    def ga(Ka: float, wn: float, xi: float) -> np.ndarray:
        den = np.polyval([1 / wn ** 2, 2 * xi / wn, 1.0], s) * (f0["Ta"] * s + 1)
        return Ka * s ** 2 / den * np.exp(-s * blocks.plant_delay_s)

    for a in (-1, 1):
        for b in (-1, 1):
            for c in (-1, 1):
                H = ga(f0["Ka"] * (1 + a * spec.robust_ka), f0["wn"] * (1 + b * spec.robust_wn),
                       f0["xi"] * (1 + c * spec.robust_xi))
                out.append(_Grid.build(blocks.with_(delay_s=blocks.delay_s + dT), w, H))
    H0 = ga(f0["Ka"], f0["wn"], f0["xi"])
    for sgn in (-1, 1):
        if dT > 0:
            out.append(_Grid.build(blocks.with_(delay_s=max(blocks.delay_s + sgn * dT, 0.0)), w, H0))
    return out


@dataclass
class AffineRows:
    """Rows ``|N0 + Nz z| <= b |M0 + Mz z|`` of one block problem (complex arrays).

    ``group`` names each row's constraint and ``f_hz`` its frequency.
    """

    N0: np.ndarray
    Nz: np.ndarray
    M0: np.ndarray
    Mz: np.ndarray
    b: np.ndarray
    group: np.ndarray
    f_hz: np.ndarray


def _ratio_bound(ctx: TuneContext, g: _Grid, inband: bool) -> np.ndarray:
    sp = ctx.spec
    rho = 10 ** ((sp.max_inband_excess_db if inband else sp.out_band_tol_db) / 20)
    return np.minimum(rho / np.abs(g.P3), 10 ** (sp.peak_db / 20))


def _attainable(g: _Grid, spec: "TuneSpec | None" = None, f_res_hz: float | None = None) -> np.ndarray:
    """Where ``|1 - Ga~ Cfa| <= limit`` is enforced: ``Re Ga~(jw) >= 0`` and ``f <= band top``.

    Below the resonance ``Re Ga~ < 0`` (cannot hold, DESIGN.md §4). Far above the band any
    strictly proper ``Cfa`` times the rolling-off ``Ga~`` has a phase past -90 deg, so
    ``|1 - Ga~ Cfa|`` tends to 1 from above; there it is reported and the out-of-band
    tolerance on ``E_dual/E_0`` governs.
    """
    m = g.Gam.real >= 0
    if spec is not None:
        m &= g.w / (2 * np.pi) <= spec.band_hz[1] * (1 + 1e-12)
    return m


def _block_terms(g: _Grid, which: str, phi: np.ndarray, psi: np.ndarray, x: np.ndarray, y: np.ndarray) -> dict[str, tuple]:
    """Affine forms (c0, C) of every loop quantity in the block variable at grid ``g``.

    ``which`` is ``"x"``, ``"y"`` (exact affine forms) or ``"xy"`` (both, products linearised).
    """
    zp = np.zeros(0)
    s = 1j * g.w
    cfa = phi @ x
    cfp = psi @ y
    dG = g.Ga - g.Gam
    if which == "xy":
        nx, ny = phi.shape[1], psi.shape[1]
        Phi = np.concatenate([phi, np.zeros((len(g.w), ny), complex)], axis=1)
        Psi = np.concatenate([np.zeros((len(g.w), nx), complex), psi], axis=1)
        zp = np.concatenate([x, y])
        zero = np.zeros((len(g.w), nx + ny), complex)
        Da = (np.ones_like(cfa), -g.Gam[:, None] * Phi)
        A = (g.A0, dG[:, None] * Phi)
        Dp = (np.ones_like(cfp), -(g.Dm * g.Gpm)[:, None] * Psi)
        Cfp = (np.zeros_like(cfp), Psi)
        Cfa = (np.zeros_like(cfa), Phi)
    elif which == "x":
        n = phi.shape[1]
        zero = np.zeros((len(g.w), n), complex)
        Da = (np.ones_like(cfa), -g.Gam[:, None] * phi)
        A = (g.A0, dG[:, None] * phi)
        Dp_v = 1.0 - g.Gpm * cfp * g.Dm
        Dp = (Dp_v, zero)
        Cfp = (cfp, zero)
        Cfa = (np.zeros_like(cfa), phi)
    else:
        n = psi.shape[1]
        zero = np.zeros((len(g.w), n), complex)
        Da = (1.0 - g.Gam * cfa, zero)
        A = (g.A0 + dG * cfa, zero)
        Dp = (np.ones_like(cfp), -(g.Dm * g.Gpm)[:, None] * psi)
        Cfp = (np.zeros_like(cfp), psi)
        Cfa = (cfa, zero)
    del s

    def mul(p: tuple, q: tuple) -> tuple:
        # product of two affine forms, one of which is constant in z
        if not np.any(p[1]):
            return p[0] * q[0], p[0][:, None] * q[1]
        if not np.any(q[1]):
            return p[0] * q[0], q[0][:, None] * p[1]
        # joint block: first-order expansion of the bilinear product at zp (not a bound;
        # the joint step is a trust-region step verified on the exact algebra)
        pv, qv = p[0] + p[1] @ zp, q[0] + q[1] @ zp
        C = qv[:, None] * p[1] + pv[:, None] * q[1]
        return pv * qv - C @ zp, C

    def add(p: tuple, q: tuple, a: float = 1.0) -> tuple:
        return p[0] + a * q[0], p[1] + a * q[1]

    DB = g.D * g.B
    Num = mul(Da, Dp)
    Den = add(mul(A, Dp), mul((g.Cp + Cfp[0], Cfp[1]), (DB, np.zeros_like(Cfp[1]))))
    P0 = (A[0] + g.Cp * DB, A[1])
    Q = mul(Cfp, (DB - g.Gpm * g.Dm * A[0], -(g.Gpm * g.Dm)[:, None] * A[1]))
    SA = mul((dG, np.zeros_like(Cfa[1])), Cfa)
    return {"Num": Num, "Den": Den, "P0": P0, "Q": Q, "SA": SA, "Da": Da}


def gname_label(gname: str) -> str:
    return {"frf": "FRF", "robust": "robust set"}.get(gname, gname)


def block_rows(ctx: TuneContext, th: Theta, which: str, x: np.ndarray, y: np.ndarray
               ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], AffineRows]:
    """Objective forms and constraint rows of the ``which`` (``"x"`` or ``"y"``) block problem.

    Returns
    -------
    (Num0, Numz, Den0, Denz)
        ``E_dual = Num/Den`` on the band grid, affine in the block variable.
    AffineRows
    """
    fam = ctx.family
    sp = ctx.spec
    rows: list[tuple] = []

    def add_rows(g: _Grid, name: str, N: tuple, M: tuple, b: np.ndarray, mask: np.ndarray | None = None) -> None:
        m = np.ones(len(g.w), bool) if mask is None else mask
        rows.append((N[0][m], N[1][m], M[0][m], M[1][m], np.broadcast_to(b, g.w.shape)[m],
                     np.full(int(m.sum()), name, dtype=object), g.w[m] / (2 * np.pi)))

    sgb = 1.0 - sp.small_gain_margin
    grids = [("band", ctx.band), ("wide", ctx.wide)] + ([("frf", ctx.frf)] if ctx.frf is not None else []) \
        + [("robust", g) for g in ctx.robust]
    obj = None
    lo, hi = sp.band_hz
    for gname, g in grids:
        s = 1j * g.w
        phi, psi = fam.cfa_resp(th, s), fam.cfp_resp(th, s)
        T = _block_terms(g, which, phi, psi, x, y)
        one = (np.ones(len(g.w), complex), np.zeros_like(T["Da"][1]))
        if gname == "band":
            obj = (T["Num"][0], T["Num"][1], T["Den"][0], T["Den"][1])
            add_rows(g, "in-band excess / peak", T["Num"], T["Den"], _ratio_bound(ctx, g, True))
            if np.isfinite(sp.max_inband_depth_db):
                # |E_dual/E_0| >= c  <=>  |Den| <= |P3| / c |Num|  (the roles of N and M swapped)
                add_rows(g, "in-band depth", T["Den"], T["Num"], np.abs(g.P3) * 10 ** (sp.max_inband_depth_db / 20))
            if np.isfinite(sp.acc_dob_limit):
                add_rows(g, "|1 - Ga~ Cfa|", T["Da"], one, sp.acc_dob_limit, _attainable(g, sp))
        elif gname == "wide":
            f = g.w / (2 * np.pi)
            out = (f < lo) | (f > hi)
            add_rows(g, "out-of-band tolerance / peak", T["Num"], T["Den"], _ratio_bound(ctx, g, False), out)
            inb = ~out
            add_rows(g, "in-band excess / peak", T["Num"], T["Den"], _ratio_bound(ctx, g, True), inb)
            add_rows(g, "small gain Cfp (model)", T["Q"], T["P0"], sgb)
            add_rows(g, "small gain Cfa (model)", T["SA"], (g.P3, np.zeros_like(T["SA"][1])), sgb)
            if np.isfinite(sp.acc_dob_limit):
                add_rows(g, "|1 - Ga~ Cfa|", T["Da"], one, sp.acc_dob_limit, _attainable(g, sp))
        else:
            b = 1.0 - sp.robust_margin if gname == "robust" else sgb
            add_rows(g, f"small gain Cfp ({gname_label(gname)})", T["Q"], T["P0"], b)
            add_rows(g, f"small gain Cfa ({gname_label(gname)})", T["SA"], (g.P3, np.zeros_like(T["SA"][1])), b)
    cat = [np.concatenate([r[i] for r in rows]) for i in range(7)]
    assert obj is not None
    return obj, AffineRows(*cat)


@dataclass
class Evaluation:
    """Exact values of the cost and of every constraint for one design (from the loop algebra)."""

    cost_db: float
    worst_inband_db: float
    worst_inband_hz: float
    values: dict[str, dict[str, float]]
    feasible: bool
    violation: float


def evaluate_batch(ctx: TuneContext, th: Theta, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact cost [dB] and worst constraint violation of many candidates at once.

    ``X`` has shape ``(m, nx)`` and ``Y`` ``(m, ny)``; model grids only (no FRF rows), for the
    screening stage of the outer search.
    """
    fam, sp = ctx.family, ctx.spec
    lo, hi = sp.band_hz
    sgb = 1.0 - sp.small_gain_margin
    viol = np.zeros(len(X))
    cost = None
    for name, g in (("band", ctx.band), ("wide", ctx.wide)):
        s = 1j * g.w
        cfa = fam.cfa_resp(th, s) @ X.T          # (K, m)
        cfp = fam.cfp_resp(th, s) @ Y.T
        c = lambda v: v[:, None]  # noqa: E731
        A = c(g.A0) + c(g.Ga - g.Gam) * cfa
        Da = 1 - c(g.Gam) * cfa
        Dp = 1 - c(g.Gpm * g.Dm) * cfp
        DB = c(g.D * g.B)
        Den = A * Dp + (c(g.Cp) + cfp) * DB
        Ed = Da * Dp / Den
        imp = 20 * np.log10(np.abs(Ed) * c(np.abs(g.P3)))
        f = g.w / (2 * np.pi)
        inb = (f >= lo * (1 - 1e-12)) & (f <= hi * (1 + 1e-12))
        if name == "band":
            cost = imp.mean(axis=0)
            if np.isfinite(sp.max_inband_depth_db):
                viol = np.maximum(viol, np.max(-sp.max_inband_depth_db - imp, axis=0) / 20)
        lim = np.where(inb, sp.max_inband_excess_db, sp.out_band_tol_db)
        viol = np.maximum(viol, np.max(imp - c(lim), axis=0) / 20)
        viol = np.maximum(viol, np.max(20 * np.log10(np.abs(Ed)) - sp.peak_db, axis=0) / 20)
        P0 = A + c(g.Cp) * DB
        sgp = np.abs(cfp) * np.abs(DB - c(g.Gpm * g.Dm) * A) / np.abs(P0)
        viol = np.maximum(viol, np.max(sgp - sgb, axis=0))
        if np.isfinite(sp.acc_dob_limit):
            att = _attainable(g, sp)
            if att.any():
                viol = np.maximum(viol, np.max(np.abs(Da[att]) - sp.acc_dob_limit, axis=0))
    assert cost is not None
    return cost, viol


def evaluate(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, *, slack: float = 1e-6) -> Evaluation:
    """Exact cost and constraint values of ``(theta, x, y)`` on the context's grids.

    ``values[name] = {"value", "limit", "margin", "freq_hz"}``: the worst value of each
    constraint (in its own units: dB for the rejection bounds, ratios otherwise) and
    ``margin = limit - value`` (>= 0 when satisfied).
    """
    fam, sp = ctx.family, ctx.spec
    res: dict[str, dict[str, float]] = {}
    lo, hi = sp.band_hz

    def resp(g: _Grid) -> dict[str, np.ndarray]:
        s = 1j * g.w
        cfa = fam.cfa_resp(th, s) @ x
        cfp = fam.cfp_resp(th, s) @ y
        A = g.A0 + (g.Ga - g.Gam) * cfa
        Da = 1 - g.Gam * cfa
        Dp = 1 - g.Gpm * cfp * g.Dm
        DB = g.D * g.B
        Den = A * Dp + (g.Cp + cfp) * DB
        P0 = A + g.Cp * DB
        return {"Ed": Da * Dp / Den, "E0": 1 / g.P3, "Da": Da,
                "sgp": np.abs(cfp) * np.abs(DB - g.Gpm * g.Dm * A) / np.abs(P0),
                "sga": np.abs((g.Ga - g.Gam) * cfa) / np.abs(g.P3)}

    rb = resp(ctx.band)
    imp = 20 * np.log10(np.abs(rb["Ed"] / rb["E0"]))
    cost = float(np.mean(imp))
    iw = int(np.argmax(imp))
    rw = resp(ctx.wide)
    fw = ctx.f_wide
    out = (fw < lo) | (fw > hi)

    def put(name: str, vals: np.ndarray, f: np.ndarray, limit: float) -> None:
        if vals.size == 0:
            return
        i = int(np.argmax(vals))
        res[name] = {"value": float(vals[i]), "limit": float(limit), "margin": float(limit - vals[i]), "freq_hz": float(f[i])}

    impw = 20 * np.log10(np.abs(rw["Ed"] / rw["E0"]))
    put("in-band excess [dB]", np.concatenate([imp, impw[~out]]), np.concatenate([ctx.f_band, fw[~out]]),
        sp.max_inband_excess_db)
    if np.isfinite(sp.max_inband_depth_db):
        put("in-band depth [dB]", -imp, ctx.f_band, sp.max_inband_depth_db)
    put("out-of-band tolerance [dB]", impw[out], fw[out], sp.out_band_tol_db)
    put("peak |E_dual| [dB]", np.concatenate([20 * np.log10(np.abs(rw["Ed"])), 20 * np.log10(np.abs(rb["Ed"]))]),
        np.concatenate([fw, ctx.f_band]), sp.peak_db)
    sgb = 1.0 - sp.small_gain_margin
    put("small gain Cfp (model)", rw["sgp"], fw, sgb)
    put("small gain Cfa (model)", rw["sga"], fw, sgb)
    if ctx.frf is not None:
        rf = resp(ctx.frf)
        ff = ctx.frf.w / (2 * np.pi)
        put("small gain Cfp (FRF)", rf["sgp"], ff, sgb)
        put("small gain Cfa (FRF)", rf["sga"], ff, sgb)
    if ctx.robust:
        rr = [resp(g) for g in ctx.robust]
        fr = ctx.robust[0].w / (2 * np.pi)
        rlim = 1.0 - sp.robust_margin
        put("small gain Cfp (robust set)", np.concatenate([r["sgp"] for r in rr]), np.tile(fr, len(rr)), rlim)
        put("small gain Cfa (robust set)", np.concatenate([r["sga"] for r in rr]), np.tile(fr, len(rr)), rlim)
    da_w, da_b = np.abs(rw["Da"]), np.abs(rb["Da"])
    att_w, att_b = _attainable(ctx.wide, sp), _attainable(ctx.band, sp)
    lim = sp.acc_dob_limit if np.isfinite(sp.acc_dob_limit) else float("inf")
    put("|1 - Ga~ Cfa| where attainable", np.concatenate([da_w[att_w], da_b[att_b]]),
        np.concatenate([fw[att_w], ctx.f_band[att_b]]), lim)
    na_vals = np.concatenate([da_w[~att_w], da_b[~att_b]])
    na_f = np.concatenate([fw[~att_w], ctx.f_band[~att_b]])
    if na_vals.size:
        i = int(np.argmax(na_vals))
        res["|1 - Ga~ Cfa| where not attainable (reported)"] = {
            "value": float(na_vals[i]), "limit": None, "margin": None, "freq_hz": float(na_f[i]),
            "region_hz": [float(na_f.min()), float(na_f.max())]}  # type: ignore[dict-item]
    if ctx.noise is not None:
        ng = ctx.noise
        sn = 1j * ng.grid.w
        var = ng.variance(fam.cfa_resp(th, sn) @ x, fam.cfp_resp(th, sn) @ y)
        val = float(10 * np.log10(var / ng.var0)) if var > 0 else -np.inf
        lim = sp.max_noise_increase_db
        res["LOS noise increase [dB]"] = {"value": val, "limit": lim, "margin": float(lim - val), "freq_hz": None,
                                          "rms_urad": float(np.sqrt(var) * 1e6)}  # type: ignore[dict-item]
    viol = max([0.0] + [-(v["margin"]) for v in res.values() if v.get("margin") is not None
                        and np.isfinite(v["margin"])])
    return Evaluation(cost_db=cost, worst_inband_db=float(imp[iw]), worst_inband_hz=float(ctx.f_band[iw]),
                      values=res, feasible=bool(viol <= slack), violation=float(viol))


def dense_check(ctx: TuneContext, th: Theta, x: np.ndarray, y: np.ndarray, n: int = 20000) -> dict[str, Any]:
    """Every constraint of ``(theta, x, y)`` re-evaluated with the wide grid replaced by ``n``
    log-spaced points (0.05 Hz to the fast Nyquist frequency; the band is covered by them too).

    The tuner imposes the pointwise bounds on its grids (200 band + 120 wide points); between
    them a bound can be exceeded slightly. This says by how much.

    Returns
    -------
    dict
        ``{"points": n, "values": {name: {value, limit, margin, freq_hz}}, "exceeded": [name, ...]}``
        (``exceeded``: margin below -1e-6).
    """
    from dataclasses import replace

    fw = np.logspace(np.log10(0.05), np.log10(0.999 * ctx.nyquist_hz), n)
    dctx = replace(ctx, wide=_Grid.build(ctx.blocks, 2 * np.pi * fw))
    ev = evaluate(dctx, th, x, y)
    exceeded = [k for k, v in ev.values.items() if v.get("margin") is not None and v["margin"] < -1e-6]
    return {"points": int(n), "values": ev.values, "exceeded": exceeded}

