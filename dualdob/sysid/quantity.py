"""What the output sensor measures: acceleration, velocity or angle, in which unit, and the FRF of
the object an experiment fits formed from it.

Orders: angle 0, velocity 1, acceleration 2 (each is ``s`` times the one before). An experiment
fits one object (``acceleration``: ``u -> a``; ``velocity``: ``v -> w``); when the output is
another quantity, its FRF is multiplied on the lines by ``(j w)^n``, ``n = order(object) -
order(output)``, with the variance by ``w^(2 n)``: exact for the continuous-time response, with no
numerical differentiation of the time series.

Sampled records (the ZOH-aware part). A DAC-held input and a sampled sensor measure the
step-invariant response of the object the sensor sees, ``G_d(e^{j w T}) = Z(w) sum_k G(j w_k) w/w_k``
with ``w_k = w + k 2 pi fs`` and the hold's kernel ``Z(w) = (1 - e^{-j w T})/(j w T)``
(``e^{-j w T/2} sinc(w T/2)``). For an output of order ``n`` below the fitted object ``G_t``,
``G = G_t/s^n`` and

    ``(j w)^n G_d / Z(w) = G_t(j w) + sum_{k != 0} G_t(j w_k) (w/w_k)^(n+1)``,

so dividing the converted lines by ``Z`` leaves the continuous ``G_t(j w)`` up to aliases damped by
``(w/w_k)^(n+1)`` (cubed for an angle), smaller than those the ZOH model of ``G_t`` itself
carries (``(w/w_k)^1``). The lines are then fitted as continuous: fitting them through the ZOH
model of ``G_t`` would add aliases the data do not hold. :func:`alias_bound` bounds what is
left for a given ``G_t``; the tests check the conversion against it.

Slope test. Over the lowest decade of the lines, ``log10 |H|`` against ``log10 f`` has a slope
(decades per decade; 1 = 20 dB/decade), taken on the part of the decade that a straight line
fits (:func:`low_frequency_slope`). A mechanical object driven by a force or torque has an
angle that is flat (spring-restrained, the paper's mirror) or falls as ``1/w^2`` (rigid body) at
low frequency; its acceleration rises as ``w^2`` or is flat. A structure states the slopes of its
acceleration object (:func:`accel_slopes`: the paper's form rises at +2 below its resonance); each
output quantity of order ``q`` then expects those slopes minus ``2 - q``. Only a response that
rises above the extrapolation of its straight part (a resonance) shows that the part lies below
the first resonance; otherwise the asymptotes above a resonance are admitted too (a band that
starts above the resonance is then not mistaken for another quantity, and the fit says what is
wrong with it). So a heavily damped plant (damping above about 0.4, no peak) is tested only
against the asymptotes of every band, which tell an angle from an acceleration only when they
differ by a whole slope. The quantity whose expected slope is
nearest the measured one is the likely quantity; when it is not the declared one (a tie is not
a contradiction) the data are refused, naming it.

Examples
--------
>>> q = output_quantity("angle", "deg")
>>> q.quantity, round(q.scale, 6), q.si_unit
('angle', 0.017453, 'rad')
>>> conversion_order("acceleration", "angle")
2
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from .errors import IdentificationError
from .frf import FRFEstimate

__all__ = ["QUANTITIES", "UNITS", "OutputQuantity", "output_quantity", "conversion_order", "hold_kernel",
           "to_object", "alias_bound", "SlopeTest", "low_frequency_slope", "accel_slopes", "velocity_slopes", "check_quantity",
           "EXPERIMENT_QUANTITY", "STRAIGHT_SLOPE_CHANGE", "RESONANCE_RISE_DECADES"]

#: Order of each quantity (the power of ``s`` from angle).
QUANTITIES = {"angle": 0, "velocity": 1, "acceleration": 2}
#: The quantity each experiment's object has as its output.
EXPERIMENT_QUANTITY = {"acceleration": "acceleration", "velocity": "velocity"}
_G0 = 9.80665
#: unit -> (quantity, factor to the SI unit of the quantity, SI unit). Linear units scale to
#: metres: a linear stage's object is then in m, m/s, m/s^2 per input unit.
UNITS: dict[str, tuple[str, float, str]] = {
    "rad": ("angle", 1.0, "rad"), "mrad": ("angle", 1e-3, "rad"), "urad": ("angle", 1e-6, "rad"),
    "deg": ("angle", math.pi / 180, "rad"), "arcsec": ("angle", math.pi / 648000, "rad"),
    "m": ("angle", 1.0, "m"), "mm": ("angle", 1e-3, "m"), "um": ("angle", 1e-6, "m"),
    "rad/s": ("velocity", 1.0, "rad/s"), "mrad/s": ("velocity", 1e-3, "rad/s"),
    "deg/s": ("velocity", math.pi / 180, "rad/s"), "m/s": ("velocity", 1.0, "m/s"),
    "mm/s": ("velocity", 1e-3, "m/s"), "um/s": ("velocity", 1e-6, "m/s"),
    "rad/s^2": ("acceleration", 1.0, "rad/s^2"), "deg/s^2": ("acceleration", math.pi / 180, "rad/s^2"),
    "m/s^2": ("acceleration", 1.0, "m/s^2"), "mm/s^2": ("acceleration", 1e-3, "m/s^2"),
    "g": ("acceleration", _G0, "m/s^2"),
}
_VOLTS = {"V": 1.0, "mV": 1e-3}
#: The lowest lines count as one asymptote while the slope of their lower half differs from
#: theirs by at most this [decades per decade] (a quarter of the spacing between quantities).
STRAIGHT_SLOPE_CHANGE = 0.25
#: A resonance above the straight part shows as the response rising this far above its
#: extrapolation [decades] (2 dB; a mode with damping below about 0.4 rises further).
RESONANCE_RISE_DECADES = 0.1


@dataclass(frozen=True)
class OutputQuantity:
    """What the output samples are.

    Attributes
    ----------
    quantity : {"acceleration", "velocity", "angle"}
    unit : str
        The unit the samples are in (``deg``, ``mV``, ...).
    scale : float
        Factor from the samples to ``si_unit`` (for ``mV``: through the sensitivity).
    si_unit : str
        ``rad``, ``rad/s``, ``rad/s^2`` or their linear counterparts.
    """

    quantity: str
    unit: str
    scale: float
    si_unit: str

    def to_json(self) -> dict[str, object]:
        return {"quantity": self.quantity, "unit": self.unit, "scale_to_si": self.scale, "si_unit": self.si_unit}


def _sensitivity(text: str) -> tuple[float, str, float, str]:
    """``"100mV/g"`` -> (volts per unit, quantity, factor of the unit to SI, SI unit)."""
    head, sep, tail = str(text).strip().partition("/")
    m = re.fullmatch(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(mV|V)\s*", head)
    if not sep or not m or tail.strip() not in UNITS:
        raise IdentificationError.on("sensitivity", f"{text!r} is not VALUE mV/UNIT or V/UNIT with UNIT one of "
                                     f"{', '.join(UNITS)} (e.g. 100mV/g or 20mV/deg/s)")
    volts = float(m.group(1)) * _VOLTS[m.group(2)]
    if not (math.isfinite(volts) and volts > 0):
        raise IdentificationError.on("sensitivity", f"{text!r} must be a positive number of volts per unit")
    q, f, si = UNITS[tail.strip()]
    return volts, q, f, si


def output_quantity(quantity: str | None, unit: str | None = None, sensitivity: str | None = None, *,
                    default: str = "acceleration") -> OutputQuantity:
    """The :class:`OutputQuantity` of the command-line options.

    Parameters
    ----------
    quantity : {"acceleration", "velocity", "angle"} or None
        ``--output-quantity``; None: the quantity of ``unit`` (or of ``sensitivity``), else ``default``.
    unit : str, optional
        ``--output-unit``: a key of :data:`UNITS`, or ``V``/``mV`` with ``sensitivity``.
    sensitivity : str, optional
        ``--output-sensitivity`` of a sensor read in volts, e.g. ``100mV/g``.
    default : str
        The experiment's own quantity.

    Raises
    ------
    IdentificationError
        An unknown unit, a unit of another quantity than the declared one, volts without a
        sensitivity, or a sensitivity without volts.

    Examples
    --------
    >>> output_quantity(None, "mV", "100mV/g").scale      # 1 mV is 0.01 g
    0.0980665
    """
    if quantity is not None and quantity not in QUANTITIES:
        raise IdentificationError.on("quantity", f"{quantity!r} unknown; use {', '.join(QUANTITIES)}")
    if unit in _VOLTS or (unit is None and sensitivity is not None):
        if sensitivity is None:
            raise IdentificationError.on(None, f"{{unit}} {unit}: a sensor read in volts needs its sensitivity; "
                                                "pass {sensitivity} (e.g. 100mV/g)")
        volts, q, f, si = _sensitivity(sensitivity)
        u = unit or "V"
        scale = _VOLTS[u] / volts * f
    else:
        if sensitivity is not None:
            raise IdentificationError.on(None, f"{{sensitivity}} is for a sensor read in volts; with {{unit}} {unit} "
                                                "drop it (or give {unit} mV)")
        if unit is None:
            q = quantity or default
            u = si = {"angle": "rad", "velocity": "rad/s", "acceleration": "rad/s^2"}[q]
            scale = 1.0
        else:
            if unit not in UNITS:
                raise IdentificationError.on("unit", f"{unit!r} unknown; use one of {', '.join(UNITS)}, "
                                                    "or mV/V with {sensitivity}")
            q, scale, si = UNITS[unit]
            u = unit
    if quantity is not None and q != quantity:
        raise IdentificationError.on(None, f"{{unit}} {u}: a unit of {q}, but {{quantity}} is {quantity}; give a unit "
                                            f"of {quantity} or {{quantity}} {q}")
    return OutputQuantity(q, u, float(scale), si)


def conversion_order(target: str, output: str) -> int:
    """``n`` such that the object's FRF is ``(j w)^n`` times the output's."""
    return QUANTITIES[target] - QUANTITIES[output]


def hold_kernel(w: np.ndarray, fs_hz: float) -> np.ndarray:
    """The zero-order hold's kernel ``Z(w) = (1 - e^{-j w T})/(j w T)`` at ``w`` [rad/s], ``T = 1/fs_hz``."""
    x = np.asarray(w, float) / float(fs_hz)
    return np.exp(-0.5j * x) * np.sinc(x / (2 * np.pi))


def to_object(frf: FRFEstimate, oq: OutputQuantity, target: str, *, hold_fs_hz: float | None = None) -> FRFEstimate:
    """The FRF of the ``target`` quantity's object from lines of output ``oq`` (module docstring).

    Parameters
    ----------
    frf : FRFEstimate
    oq : OutputQuantity
    target : {"acceleration", "velocity"}
        The quantity of the fitted object's output.
    hold_fs_hz : float, optional
        The record's rate when it was sampled with a zero-order-held input: the lines are also
        divided by :func:`hold_kernel` (only when ``n != 0``), leaving the continuous object.

    Returns
    -------
    FRFEstimate
        ``frf`` itself when nothing changes; else the converted lines with a note.

    Examples
    --------
    >>> E = FRFEstimate("acceleration", "h1", np.array([1.0]), np.array([1.0 + 0j]), np.array([0.01]), None)
    >>> G = to_object(E, output_quantity("angle"), "acceleration")
    >>> complex(np.round(G.H[0], 6)), float(np.round(G.variance[0], 4))       # (j 2 pi)^2 = -39.48
    ((-39.478418+0j), 15.5855)
    """
    n = conversion_order(target, oq.quantity)
    if n == 0 and oq.scale == 1.0:
        return frf
    w = 2 * np.pi * np.asarray(frf.freq_hz, float)
    factor = oq.scale * (1j * w) ** n
    note = f"output {oq.quantity} in {oq.unit}" + (f" (x {oq.scale:.6g} to {oq.si_unit})" if oq.scale != 1 else "")
    if n:
        note += f"; {target} FRF formed on the lines as (j w)^{n} times the {oq.quantity} FRF"
        if hold_fs_hz:
            factor = factor / hold_kernel(w, hold_fs_hz)
            note += (f", divided by the hold kernel at {hold_fs_hz:g} Hz (the continuous object; aliases damped "
                     f"by (f/f_k)^{n + 1})")
    var = None if frf.variance is None else np.asarray(frf.variance) * np.abs(factor) ** 2
    return replace(frf, H=np.asarray(frf.H) * factor, variance=var, notes=tuple(frf.notes) + (note,))


def alias_bound(g: object, freq_hz: np.ndarray, fs_hz: float, n: int, *, kmax: int = 2000) -> np.ndarray:
    """Upper bound of ``|sum_{k != 0} G_t(j w_k) (w/w_k)^(n+1)|`` (module docstring), the error left
    by :func:`to_object` with a hold, for the continuous object ``g`` (callable on ``s``).

    The sum runs over ``0 < |k| <= kmax``; the tail is bounded with ``|G_t(j w_k)| <=
    |G_t(j w_kmax)| kmax/|k|`` (a proper object of relative degree >= 1 past its last corner) by
    ``2 |G_t| (w/w_kmax)^(n+1) kmax / (n+1)``.
    """
    f = np.asarray(freq_hz, float)
    w = 2 * np.pi * f
    ws = 2 * np.pi * fs_hz
    tot = np.zeros(f.size)
    for k in range(1, kmax + 1):
        for sg in (1, -1):
            wk = w + sg * k * ws
            tot += np.abs(np.asarray(g(1j * wk))) * np.abs(w / wk) ** (n + 1)
    wK = w + kmax * ws
    tot += 2 * np.abs(np.asarray(g(1j * wK))) * np.abs(w / wK) ** (n + 1) * kmax / (n + 1)
    return tot


@dataclass(frozen=True)
class SlopeTest:
    """The low-frequency slope of an FRF and what it says about the output quantity.

    Attributes
    ----------
    slope : float
        Least-squares slope of ``log10 |H|`` on ``log10 f`` [decades per decade].
    f_lo_hz, f_hi_hz : float
        The lines it was measured on.
    n_lines : int
    expected : dict of str to tuple of float
        The slopes each quantity would show for the structure.
    likely : str
        The quantity whose expected slope is nearest.
    declared : str
    ok : bool
    """

    slope: float
    f_lo_hz: float
    f_hi_hz: float
    n_lines: int
    expected: dict[str, tuple[float, ...]]
    likely: str
    declared: str
    ok: bool

    def to_json(self) -> dict[str, object]:
        return {"slope_decades_per_decade": self.slope, "band_hz": [self.f_lo_hz, self.f_hi_hz],
                "n_lines": self.n_lines, "expected": {k: list(v) for k, v in self.expected.items()},
                "likely": self.likely, "declared": self.declared, "ok": self.ok}


def low_frequency_slope(freq_hz: np.ndarray, H: np.ndarray, *, min_span: float = 1.5,
                        max_change: float = STRAIGHT_SLOPE_CHANGE,
                        rise: float = RESONANCE_RISE_DECADES) -> tuple[float, float, float, int, bool] | None:
    """Slope of ``log10 |H|`` over the straight part of the lowest decade: ``(slope, f_lo, f_hi, n, peak)``.

    The lines of ``[f_lo, f_hi]``, first ``f_hi = 10 f_lo``, are fitted by a line in log-log and
    so is their lower half (up to ``sqrt(f_lo f_hi)``); while the two slopes differ by more than
    ``max_change`` (the response bends), ``f_hi`` moves down to that midpoint. ``peak`` says that
    the lines, divided by ``f^k`` (``k`` the whole slope nearest the straight part's: asymptotes
    have whole slopes), rise more than ``rise`` decades above the lowest: a resonance lies above
    the lowest lines, so the straight part is the asymptote below the first resonance. (A mode
    may be one line wide on a coarse grid, so the lines are not smoothed; a line 26 % off by
    noise can fake a peak, which only makes the test stricter.)
    Without a peak (a plateau, a lag, a heavily damped mode) the lines may as well lie above a
    resonance. None when the window can no longer be halved into two parts of 2 lines and
    ``min_span`` each before it is straight.

    Examples
    --------
    >>> f = np.geomspace(1, 100, 30)
    >>> round(low_frequency_slope(f, (2j * np.pi * f) ** 2)[0], 6)
    2.0
    """
    f = np.asarray(freq_hz, float)
    a = np.abs(np.asarray(H))
    ok = (f > 0) & (a > 0) & np.isfinite(a)
    f, a = f[ok], a[ok]
    if f.size < 2:
        return None
    order = np.argsort(f)
    f, a = f[order], a[order]
    x, y = np.log10(f), np.log10(a)
    lo = float(f[0])
    hi = 10 * lo

    def line(m: np.ndarray) -> np.ndarray:
        return np.polyfit(x[m], y[m], 1)

    while True:
        m = f <= hi * (1 + 1e-12)
        n = int(m.sum())
        if n < 2 or f[m].max() < min_span * lo:
            return None
        c = line(m)
        mid = math.sqrt(lo * float(f[m].max()))
        half = f <= mid
        if int(half.sum()) < 2 or mid < min_span * lo:
            # too few lines to check the straightness (e.g. 3 lines across a resonance just above
            # the lowest one): no asymptote to measure
            return None
        if abs(c[0] - line(half)[0]) <= max_change:
            break
        hi = mid
    # asymptotes have whole slopes: the lines, divided by f^k for the nearest whole k and by the
    # straight part's level, show a resonance as a rise
    k = round(float(c[0]))
    z = y - k * x
    peak = bool(z.max() - z[0] > rise)
    return float(c[0]), lo, float(f[m].max()), n, peak


def accel_slopes(ga_form: str = "paper", *, below_resonance: bool = True, sampled: bool = False) -> tuple[float, ...]:
    """Slopes the acceleration object of a ``Ga`` structure may have over its lowest lines.

    Below its first resonance the paper's form ``Ka s^2/(...)`` rises at +2 (a spring-restrained
    mirror); a structure that may hold a rigid body (flat acceleration) or a spring gives
    ``(0, 2)``. When the lines may lie above a resonance (``below_resonance=False``), the
    asymptotes there count too: flat between the resonance and the lag, -1 above the lag.
    A record sampled through a hold (``sampled``) of an object of relative degree 1 holds
    aliases ``sum_k G(j w_k) w/w_k`` that rise at +1 (the hold's weighting) and outgrow the
    ``s^2`` part at low frequency when the object's high-frequency gain is large: +1 counts then.
    """
    low = (2.0,) if ga_form == "paper" else (0.0, 2.0)
    if sampled:
        low = low + (1.0,)
    return low if below_resonance else tuple(sorted(set(low) | {0.0, -1.0}, reverse=True))


def velocity_slopes(*, below_resonance: bool = True) -> tuple[float, ...]:
    """Slopes of the closed velocity loop's object ``w/v`` over its lowest lines: flat inside its
    bandwidth, falling by 1 or 2 above its corners."""
    return (0.0,) if below_resonance else (0.0, -1.0, -2.0)


def check_quantity(freq_hz: np.ndarray, H: np.ndarray, declared: str,
                   object_slopes: Callable[[bool], Sequence[float]], *, target: str,
                   structure: str = "the paper's form", min_lines: int = 8) -> SlopeTest | None:
    """The slope test (module docstring) on the lines of the output as measured.

    Parameters
    ----------
    freq_hz, H : ndarray
        The FRF of the declared output (before :func:`to_object`).
    declared : str
        The declared output quantity.
    object_slopes : callable
        ``object_slopes(below_resonance)``: the slopes of the fitted object (whose output is
        ``target``) over its lowest lines, below its first resonance or anywhere
        (:func:`accel_slopes`, :func:`velocity_slopes`).
    target : str
        The quantity of the object's output.
    structure : str
        Named in the message.
    min_lines : int
        Fewer lines are not tested (the fit refuses them with its own reason).

    Returns
    -------
    SlopeTest or None
        None when the lowest lines give no straight part to measure (:func:`low_frequency_slope`).

    Raises
    ------
    IdentificationError
        The measured slope is nearer that of another quantity than that of the declared one.
    """
    got = low_frequency_slope(freq_hz, H) if np.size(freq_hz) >= min_lines else None
    if got is None:
        return None
    slope, lo, hi, n, peak = got
    expected = {q: tuple(e - QUANTITIES[target] + o for e in object_slopes(peak)) for q, o in QUANTITIES.items()}
    dist = {q: min(abs(slope - e) for e in v) for q, v in expected.items()}
    best = min(dist.values())
    likely = declared if dist[declared] <= best + 1e-12 else min(dist, key=dist.__getitem__)
    res = SlopeTest(slope, lo, hi, n, expected, likely, declared, likely == declared)
    if not res.ok:
        rigid = ("; or the plant has no spring and needs a structure with a rigid body: {identify.ga_form} modes:1 or auto"
                 if declared == "acceleration" and likely == "angle" else "")
        exp = " or ".join(f"{e:+.0f}" for e in expected[declared])
        raise IdentificationError.on(
            None, f"output quantity: the data contradict the declared {declared}: over the lowest decade "
            f"{lo:.3g}-{hi:.3g} Hz |H| changes by {slope:+.2f} decades per decade ({20 * slope:+.0f} dB/decade), "
            f"where the {declared} of {structure} changes by {exp}; it behaves like {_article(likely)} {likely}: "
            f"declare it with {{identify.quantity}} {likely} (or check {{identify.experiment}} and the output column{rigid})")
    return res


def _article(word: str) -> str:
    return "an" if word[0] in "aeiou" else "a"
