r"""The three loops of a platform: their crossovers and margins, and a design of Ca, Cv, Cp.

Crossovers. Each loop is read with the loops inside it closed and the loops outside it open,
the way a rig's loops are commissioned from the inside out (DESIGN.md §2, three loops without
observers):

* acceleration loop ``L_a = Ga Ca exp(-s T_h)`` (``T_h`` the fast loop's hold delay);
* velocity loop ``L_w = Cv T_a / s`` with ``T_a = L_a / (1 + L_a)``;
* position loop ``L_p = Cp D T_w / s`` with ``T_w = L_w / (1 + L_w)``, which is the loop
  transfer at the break point ``v`` of :mod:`dualdob.loops.diskmargin` with ``Cfa = Cfp = 0``.

The crossover of a loop is its highest gain crossover (the last frequency where ``|L|`` falls
through 1), on a log grid refined by interpolation in ``log |L|``.

Design (:func:`design_loops`). Fixed shapes, one gain each, set so that each loop crosses over
at its stated frequency (inside out, each gain from the loop it closes):

* ``Ca = sigma k_a / ((s/(w_a/r_1) + 1) (s/(r_2 w_a) + 1))``: integral action from a decade or
  more below the crossover ``w_a`` (a pole, not an integrator: Ca must be stable), a roll-off
  above it; ``sigma`` the sign of ``Ga`` at ``w_a`` (a plant may have a negative gain);
* ``Cv = k_v (s/(w_v/r_3) + 1) / (s (s/(r_4 w_v) + 1))``: PI with a roll-off;
* ``Cp = k_p (s/(w_p/r_5) + 1) / (s/(w_p/(r_5 r_6)) + 1)``: a lag-lead (integral action below
  ``w_p/(r_5 r_6)``, the shape of the reference platform's Eq. 37).

The shape ratios ``r`` are searched (seeded draws in a box, then Nelder-Mead on their
logarithms) to maximise the smallest balanced disk margin ``alpha`` of the three loops at the
break points ``u``, ``r_a`` and ``v`` (:func:`dualdob.loops.diskmargin.disk_margins`, the measure
``platform check`` and the tuner's goals use) up to :data:`ALPHA_ENOUGH`; beyond it, margin is
traded for integral action (larger ``r_1``, ``r_3``, ``r_6``: more low-frequency loop gain, which
is what rejects disturbances), with a small weight. The best design is accepted only if the exact
multi-rate loop is stable (:func:`dualdob.sim.multirate_stability`) and every margin meets the
goal (default 6 dB and 30 deg, i.e. ``alpha >= 0.666``). The search sees a 400-point grid; the
reported margins are recomputed on the dense grid with the refinement of ``disk_margins``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from dualdob.errors import SpecificationError
from dualdob.lti import Rational
from dualdob.platform import Platform
from dualdob.sim import multirate_stability

from .algebra import LoopBlocks, frequency_grid, hz_to_rad
from .diskmargin import BREAK_POINTS, DiskMargins, alpha_for_margins, disk_margins

__all__ = ["LOOPS", "LoopSummary", "LoopDesign", "loop_transfers", "crossover_hz", "loop_summary",
           "default_crossovers_hz", "check_crossovers", "design_loops", "CROSSOVER_FIELDS"]

#: The three loops, inside out.
LOOPS = ("acceleration", "velocity", "position")
#: The field that states each loop's crossover [Hz] in the errors that refuse it.
CROSSOVER_FIELDS = {"acceleration": "crossover_a", "velocity": "crossover_v", "position": "crossover_p"}
#: Crossovers may be at most this fraction of the rate their loop runs at.
MAX_CROSSOVER_FRACTION = 0.1
#: Disk margin beyond which the shape search prefers integral action (10 dB, 54 deg).
ALPHA_ENOUGH = 1.04
#: Weight of the integral action (mean log of r1, r3, r6) against alpha in the search.
INTEGRAL_WEIGHT = 0.02


@dataclass(frozen=True)
class LoopSummary:
    """Crossovers, disk margins and multi-rate stability of a platform's three loops.

    Attributes
    ----------
    crossovers_hz : dict of str to float
        Highest gain crossover of each loop of :data:`LOOPS` [Hz] (``nan`` when ``|L| < 1``
        everywhere on the grid).
    margins : DiskMargins
        Balanced disk margins at ``u``, ``r_a``, ``v`` of the three loops (no observers).
    spectral_radius : float
        Of the one-frame monodromy matrix of the exact multi-rate loop (stable below 1).
    stable : bool
    """

    crossovers_hz: dict[str, float]
    margins: DiskMargins
    spectral_radius: float
    stable: bool

    @property
    def min_alpha(self) -> float:
        """Smallest balanced disk margin of the three break points."""
        return min(self.margins[p].alpha for p in BREAK_POINTS)

    def meets(self, gm_db: float, pm_deg: float) -> bool:
        """Stable, and every break point has at least ``gm_db`` [dB] and ``pm_deg`` [deg]."""
        return self.stable and all(self.margins[p].gain_margin_db >= gm_db and self.margins[p].phase_margin_deg >= pm_deg
                                   for p in BREAK_POINTS)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"crossovers_hz": {k: (None if not math.isfinite(v) else v) for k, v in self.crossovers_hz.items()},
                "disk_margins": self.margins.to_dict(), "spectral_radius": self.spectral_radius,
                "stable": self.stable}


@dataclass(frozen=True)
class LoopDesign:
    """Controllers from :func:`design_loops` and what they achieve.

    Attributes
    ----------
    Ca, Cv, Cp : Rational
    targets_hz : dict of str to float
        The stated crossovers [Hz].
    shape : dict of str to float
        The shape ratios ``r1 .. r6`` (module docstring).
    summary : LoopSummary
        Of the platform with these controllers.
    """

    Ca: Rational
    Cv: Rational
    Cp: Rational
    targets_hz: dict[str, float]
    shape: dict[str, float]
    summary: LoopSummary


def loop_transfers(blocks: LoopBlocks, w: Any) -> dict[str, np.ndarray]:
    """Loop transfers ``L_a``, ``L_w``, ``L_p`` of :data:`LOOPS` at ``w`` [rad/s] (module docstring).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> L = loop_transfers(LoopBlocks.from_platform(load_platform()), hz_to_rad([1.0]))
    >>> sorted(L)
    ['acceleration', 'position', 'velocity']
    """
    w = np.asarray(w, dtype=float)
    s = 1j * w
    La = blocks.Ga(s) * np.exp(-s * blocks.plant_dead_time_s) * blocks.Ca(s)
    Ta = La / (1 + La)
    Lw = blocks.Cv(s) * Ta / s
    Tw = Lw / (1 + Lw)
    Lp = blocks.Cp(s) * np.exp(-s * blocks.delay_s) * Tw / s
    return {"acceleration": La, "velocity": Lw, "position": Lp}


def crossover_hz(f_hz: Any, L: Any) -> float:
    """Highest frequency [Hz] where ``|L|`` falls through 1 on the grid ``f_hz`` (log-interpolated);
    ``nan`` if ``|L|`` never reaches 1.

    Examples
    --------
    >>> f = frequency_grid(0.1, 1000.0, 200)
    >>> round(crossover_hz(f, 10.0 / (2j * np.pi * f)), 3)   # 10/s crosses at 10/(2 pi) Hz
    1.592
    """
    f = np.asarray(f_hz, float)
    g = np.log(np.abs(np.asarray(L)))
    above = np.flatnonzero((g[:-1] >= 0) & (g[1:] < 0))
    if above.size == 0:
        return float("nan")
    i = int(above[-1])
    t = g[i] / (g[i] - g[i + 1])
    return float(np.exp(np.log(f[i]) + t * (np.log(f[i + 1]) - np.log(f[i]))))


def loop_summary(platform: Platform, *, n_grid: int = 4000) -> LoopSummary:
    """Crossovers, disk margins (dense grid, refined) and multi-rate stability of the three loops.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> s = loop_summary(load_platform())
    >>> s.stable, round(s.margins["v"].phase_margin_deg)
    (True, 44)
    """
    blocks = LoopBlocks.from_platform(platform, None)
    # the grid of loops.analysis.dense_grid_hz (0.01 Hz to the fast Nyquist frequency), built
    # here because that module imports python-control, a second of start-up this needs nowhere
    f = frequency_grid(0.01, platform.rates.nyquist_hz, n_grid)
    L = loop_transfers(blocks, hz_to_rad(f))
    xo = {k: crossover_hz(f, L[k]) for k in LOOPS}
    dm = disk_margins(blocks, f)
    ms = multirate_stability(platform, None)
    return LoopSummary(xo, dm, float(ms.spectral_radius), bool(ms.stable))


def default_crossovers_hz(fast_hz: float, ccd_hz: float) -> dict[str, float]:
    """Default crossovers from the rates [Hz]: acceleration ``fast/50``, velocity ``fast/125``,
    position ``ccd/40`` (the reference platform's loops at 5 kHz / 100 Hz cross over near 100,
    40 and 2.5 Hz), the velocity loop kept at least 4x above the position loop.

    Examples
    --------
    >>> default_crossovers_hz(5000.0, 100.0)
    {'acceleration': 100.0, 'velocity': 40.0, 'position': 2.5}
    """
    pos = ccd_hz / 40.0
    vel = max(fast_hz / 125.0, 4.0 * pos)
    acc = max(fast_hz / 50.0, 2.5 * vel)
    return {"acceleration": acc, "velocity": vel, "position": pos}


def check_crossovers(targets_hz: dict[str, float], fast_hz: float, ccd_hz: float, delay_s: float) -> None:
    """Refuse crossovers the loops cannot reach: above a tenth of their loop's rate, not
    increasing inwards, or a position crossover whose CCD delay alone costs more than 60 deg
    of phase (``2 pi f_p delay_s``).

    Raises
    ------
    SpecificationError
        Naming the option (by the fields of :data:`CROSSOVER_FIELDS`) and the limit.
    """
    opt = CROSSOVER_FIELDS
    rate = {"acceleration": fast_hz, "velocity": fast_hz, "position": ccd_hz}
    for k in LOOPS:
        f = targets_hz[k]
        if not (math.isfinite(f) and f > 0):
            raise SpecificationError.on(opt[k], f"{f!r} Hz must be a positive frequency")
        lim = MAX_CROSSOVER_FRACTION * rate[k]
        if f > lim * (1 + 1e-12):
            raise SpecificationError.on(opt[k], f"{f:g} Hz is above a tenth of the {rate[k]:g} Hz rate its loop runs "
                                        f"at; give at most {lim:g} Hz")
    if not targets_hz["position"] < targets_hz["velocity"] < targets_hz["acceleration"]:
        raise SpecificationError.on(None, f"crossovers must increase inwards (position < velocity < acceleration), got "
                                    f"{targets_hz['position']:g} / {targets_hz['velocity']:g} / "
                                    f"{targets_hz['acceleration']:g} Hz; change {{{opt['position']}}}, "
                                    f"{{{opt['velocity']}}} or {{{opt['acceleration']}}}")
    lag = math.degrees(2 * math.pi * targets_hz["position"] * delay_s)
    if lag > 60.0:
        most = math.radians(60.0) / (2 * math.pi * delay_s)
        raise SpecificationError.on(opt["position"], f"the CCD delay of {1e3 * delay_s:.4g} ms (latency + half a frame) "
                                    f"costs {lag:.0f} deg of phase at {targets_hz['position']:g} Hz, leaving no room for "
                                    f"a 30 deg margin; give at most {most:.3g} Hz or lower {{ccd_latency_frames}}")


# ----------------------------------------------------------------------------- design
_SHAPE0 = {"r1": 10.0, "r2": 5.0, "r3": 3.0, "r4": 5.0, "r5": 3.0, "r6": 5.0}
_SHAPE_BOUNDS = {"r1": (3.0, 300.0), "r2": (2.0, 30.0), "r3": (1.5, 30.0), "r4": (2.0, 30.0),
                 "r5": (1.2, 20.0), "r6": (1.5, 100.0)}


def _lag(w: float) -> np.ndarray:
    """Coefficients of ``s/w + 1``."""
    return np.array([1.0 / w, 1.0])


def _shapes(r: dict[str, float], wc: dict[str, float], sigma: float) -> tuple[Rational, Rational, Rational]:
    """Unit-gain controllers of the module docstring's shapes."""
    wa, wv, wp = wc["acceleration"], wc["velocity"], wc["position"]
    Ca = Rational(np.array([sigma]), np.polymul(_lag(wa / r["r1"]), _lag(r["r2"] * wa)))
    Cv = Rational(_lag(wv / r["r3"]), np.polymul([1.0, 0.0], _lag(r["r4"] * wv)))
    Cp = Rational(_lag(wp / r["r5"]), _lag(wp / (r["r5"] * r["r6"])))
    return Ca, Cv, Cp


def _gained(blocks: LoopBlocks, r: dict[str, float], wc: dict[str, float], sigma: float) -> LoopBlocks:
    """Blocks with each controller's gain set so that its loop has ``|L| = 1`` at its target."""
    Ca, Cv, Cp = _shapes(r, wc, sigma)
    b = blocks.with_(Ca=Ca, Cv=Cv, Cp=Cp)
    for name, loop in (("Ca", "acceleration"), ("Cv", "velocity"), ("Cp", "position")):
        L = loop_transfers(b, np.array([wc[loop]]))[loop][0]
        k = 1.0 / abs(L) if abs(L) > 0 and np.isfinite(L) else 1.0
        b = b.with_(**{name: getattr(b, name) * k})
    return b


def _min_alpha(blocks: LoopBlocks, f: np.ndarray) -> float:
    dm = disk_margins(blocks, f, refine=False)
    a = min(dm[p].alpha for p in BREAK_POINTS)
    return float(a) if np.isfinite(a) else 0.0


def design_loops(platform: Platform, targets_hz: dict[str, float] | None = None, *, gm_db: float = 6.0,
                 pm_deg: float = 30.0, max_iter: int = 150) -> LoopDesign:
    """Design Ca, Cv, Cp of ``platform``'s plant model for stated crossovers (module docstring).

    Parameters
    ----------
    platform : Platform
        Its ``Ga_model`` (the plant the rig's engineer knows), rates and delays are used; its
        controllers are replaced.
    targets_hz : dict, optional
        Crossovers of :data:`LOOPS` [Hz] (default :func:`default_crossovers_hz`).
    gm_db, pm_deg : float
        Disk margins every break point must reach [dB], [deg].
    max_iter : int
        Nelder-Mead iterations of the shape search.

    Returns
    -------
    LoopDesign
        ``summary.meets(gm_db, pm_deg)`` says whether the goal was reached; the caller decides
        what to do when not (``platform init`` refuses to write the file).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> d = design_loops(load_platform())
    >>> d.summary.meets(6.0, 30.0)
    True
    """
    r = platform.rates
    targets = dict(default_crossovers_hz(r.fast_hz, r.ccd_hz) if targets_hz is None else targets_hz)
    check_crossovers(targets, r.fast_hz, r.ccd_hz, platform.delay_s)
    wc = {k: float(hz_to_rad(v)) for k, v in targets.items()}
    nominal = platform.with_changes(Ga=platform.Ga_model)
    blocks = LoopBlocks.from_platform(nominal, None)
    # the sign of the plant's gain: that of Re Ga over the decade either side of the acceleration
    # crossover, by majority (a resonance pair flips the sign between its anti-resonance and
    # resonance, a narrow band a crossover may fall in)
    around = hz_to_rad(frequency_grid(targets["acceleration"] / 10, min(targets["acceleration"] * 10, r.nyquist_hz), 200))
    sigma = 1.0 if np.mean(blocks.Ga(1j * around).real >= 0) >= 0.5 else -1.0
    f = frequency_grid(min(0.01, targets["position"] / 100), r.nyquist_hz, 400)
    keys = list(_SHAPE0)
    lo = np.log([_SHAPE_BOUNDS[k][0] for k in keys])
    hi = np.log([_SHAPE_BOUNDS[k][1] for k in keys])

    def shape_of(x: np.ndarray) -> dict[str, float]:
        return dict(zip(keys, np.exp(np.clip(x, lo, hi)).tolist()))

    integral = [keys.index(k) for k in ("r1", "r3", "r6")]

    def cost(x: np.ndarray) -> float:
        a = _min_alpha(_gained(blocks, shape_of(x), wc, sigma), f)
        return -min(a, ALPHA_ENOUGH) - INTEGRAL_WEIGHT * float(np.mean(np.clip(x, lo, hi)[integral]))

    rng = np.random.default_rng(0)    # the coarse starts: the default shape and seeded draws in the box
    starts = [np.log([_SHAPE0[k] for k in keys])] + [lo + (hi - lo) * rng.random(len(keys)) for _ in range(24)]
    ranked = sorted(starts, key=cost)
    best = None
    for x0 in ranked[:3]:
        res = scipy.optimize.minimize(cost, x0, method="Nelder-Mead",
                                      options={"maxiter": max_iter, "xatol": 1e-3, "fatol": 1e-4})
        cand = np.clip(res.x, lo, hi)
        b = _gained(blocks, shape_of(cand), wc, sigma)
        summary = loop_summary(nominal.with_changes(Ca=b.Ca, Cv=b.Cv, Cp=b.Cp))
        if best is None or (summary.stable, summary.min_alpha) > (best[1].stable, best[1].min_alpha):
            best = (cand, summary, b)
        if summary.meets(gm_db, pm_deg) and summary.min_alpha >= alpha_for_margins(gm_db, pm_deg):
            break
    assert best is not None
    cand, summary, b = best
    return LoopDesign(Ca=b.Ca, Cv=b.Cv, Cp=b.Cp, targets_hz=targets, shape=shape_of(cand), summary=summary)
