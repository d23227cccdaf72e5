r"""Measured accuracy of every exported realisation against float64, and the verdict on it.

The pole check of :mod:`dualdob.firmware.quantize` says whether a format can hold a filter's
poles at all; it does not say how far the firmware's output is from the design. A notch at
1 Hz at 5 kHz (pole radius 0.99987) passes the float32 pole check, yet CMSIS
``arm_biquad_cascade_df2T_f32`` with its float32-rounded coefficients is 1.8 % of the output
peak away from float64. So every realisation the header offers is *run* on a stated test
signal and compared with ``scipy.signal.sosfilt`` of the designed (f64) sections:

============  ==========================================================  ==========
realisation   kernel                                                      bound
============  ==========================================================  ==========
``f32-df2T``  CMSIS ``arm_biquad_cascade_df2T_f32`` on ``_CMSIS_F32``     1e-4
``f32-df1``   CMSIS ``arm_biquad_cascade_df1_f32`` on ``_CMSIS_F32``      1e-4
``ref32``     the header's ``{p}_sos_ref`` on ``_REF`` in float           1e-4
              (:func:`~dualdob.firmware.realization.reference_filter`,
              the Python model of the C code, tested bit-exact against gcc)
``q31``       CMSIS ``arm_biquad_cascade_df1_q31`` on ``_CMSIS_Q31``      1e-4
``q15``       CMSIS ``arm_biquad_cascade_df1_q15`` on ``_CMSIS_Q15``      1e-2
``f64-df2T``  CMSIS ``arm_biquad_cascade_df2T_f64`` on ``_CMSIS_F64``     1e-4
============  ==========================================================  ==========

The error is ``max |y - y64| / max |y64|`` (relative to the output peak). Above the bound
``dualdob export`` warns; above ``REFUSE_FACTOR = 10`` times the bound it refuses (one line:
filter, realisation, figure, reason, fix) unless ``--allow-inexact``. Two levels because the
bound cannot always hold: ``CFA_GA`` contains the plant model's own pole pair (6.6 Hz at
5 kHz, radius 0.9971 on the reference), which no choice of ``Cfa`` removes, and the CMSIS f32
direct forms put it 2e-4 from float64 with the paper's design (the ``_REF`` realisation:
2e-7). The tuner's firmware goal is the refusal level, so a design it returns exports. Test signal: 4000
samples of white Gaussian noise, ``numpy.random.default_rng(0)``. Floating formats take it as
is (rounded to float32); fixed-point formats take it scaled so that the largest of the input
and the stage outputs (float64) peaks at half of full scale (a signal that uses the word
without overflowing any stage) and rounded to the word, and the float64 reference runs on that
same rounded input: the figure is the kernel's (coefficient rounding and arithmetic), not the
input quantisation's. The bounds: 1e-4 for the single-precision and 32-bit formats (the goal:
four decimal digits), 1e-2 for q15 (a 16-bit word holds 4.5 decimal digits of full scale, and
a filter's output rarely uses all of it).

The CMSIS kernels are those of the ``cmsisdsp`` package (the real CMSIS-DSP C sources, a
runtime dependency of dualdob), so the figure is what the target computes, up to the target's
own float rounding mode (round to nearest on Cortex-M4F and x86-64 SSE alike).

:func:`check_realisable` is the same check on a design and a format, for the tuner's goal.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Sequence

import cmsisdsp as dsp
import numpy as np
import scipy.signal

from dualdob.discretize import DiscreteDesign, DiscreteFilter, discretize, discretize_design
from dualdob.errors import DualdobInputError, Worded
from dualdob.lti import Rational
from dualdob.platform import Design, Platform

from .quantize import QuantizedFilter, check_poles, quantize_filter
from .realization import reference_coefficients, reference_filter
from .targets import DEFAULT_TARGET, TARGETS, resolve_target

__all__ = ["min_notch_hz", "TEST_SIGNAL", "BOUNDS", "REFUSE_FACTOR", "InexactRealisationError",
           "refusal_line", "RealisationCheck", "RealisabilityReport", "test_signal", "measure_filter", "check_realisable",
           "model_pole_refusal"]

#: The stated test signal.
TEST_SIGNAL = "4000 samples of white Gaussian noise, numpy.random.default_rng(0)"
#: Relative error bound (of the output peak) per realisation.
BOUNDS = {"f32-df2T": 1e-4, "f32-df1": 1e-4, "ref32": 1e-4, "q31": 1e-4, "q15": 1e-2, "f64-df2T": 1e-4}
#: Export warns above ``BOUNDS`` and refuses above ``REFUSE_FACTOR * BOUNDS`` (module docstring).
REFUSE_FACTOR = 10.0
_DOB = (("CFA", "Cfa"), ("CFA_GA", "CfaGa"), ("CFP", "Cfp"), ("CFP_GP", "CfpGp"))
_BITS = {"q31": 31, "q15": 15}


def test_signal(n: int = 4000, seed: int = 0) -> np.ndarray:
    """The stated test signal: ``n`` samples of ``default_rng(seed).standard_normal``."""
    return np.random.default_rng(seed).standard_normal(n)


class InexactRealisationError(DualdobInputError):
    """An exported realisation is further from float64 than the refusal bound."""


@dataclass(frozen=True)
class RealisationCheck:
    """One filter in one realisation, measured.

    Attributes
    ----------
    key : str
        Header name of the filter (``CFA``, ``CFA_GA``, ``CFP``, ``CFP_GP``, ...).
    realisation : str
        One of :data:`BOUNDS`.
    error : float
        ``max |y - y64| / max |y64|`` on the test signal (``inf`` when the format cannot hold it).
    bound : float
    ok : bool
    reason : str
        Why (pole radius of the worst section against the format's coefficient resolution,
        or the quantiser's refusal).
    """

    key: str
    realisation: str
    error: float
    bound: float
    ok: bool
    reason: str

    @property
    def refused(self) -> bool:
        """Above ``REFUSE_FACTOR * bound`` (export refuses; the tuner's goal)."""
        return not (np.isfinite(self.error) and self.error <= REFUSE_FACTOR * self.bound)

    def to_dict(self) -> dict[str, Any]:
        return {"filter": self.key, "realisation": self.realisation,
                "error": float(self.error) if np.isfinite(self.error) else None,
                "bound": self.bound, "refuse_above": REFUSE_FACTOR * self.bound, "ok": self.ok,
                "refused": self.refused, "reason": self.reason}


def _cmsis_float(q: QuantizedFilter, x: np.ndarray, form: str) -> np.ndarray:
    c = np.asarray(q.cmsis, dtype=np.float32)
    n = q.num_stages
    if form == "df2T":
        inst = dsp.arm_biquad_cascade_df2T_instance_f32()
        dsp.arm_biquad_cascade_df2T_init_f32(inst, n, c, np.zeros(2 * n, dtype=np.float32))
        return np.asarray(dsp.arm_biquad_cascade_df2T_f32(inst, x.astype(np.float32)), dtype=float)
    if form == "f64":
        inst64 = dsp.arm_biquad_cascade_df2T_instance_f64()
        dsp.arm_biquad_cascade_df2T_init_f64(inst64, n, np.asarray(q.cmsis, dtype=np.float64), np.zeros(2 * n))
        return np.asarray(dsp.arm_biquad_cascade_df2T_f64(inst64, x.astype(np.float64)), dtype=float)
    inst = dsp.arm_biquad_casd_df1_inst_f32()
    dsp.arm_biquad_cascade_df1_init_f32(inst, n, c, np.zeros(4 * n, dtype=np.float32))
    return np.asarray(dsp.arm_biquad_cascade_df1_f32(inst, x.astype(np.float32)), dtype=float)


def _cmsis_fixed(q: QuantizedFilter, xi: np.ndarray) -> np.ndarray:
    n = q.num_stages
    if q.fmt == "q31":
        inst = dsp.arm_biquad_casd_df1_inst_q31()
        dsp.arm_biquad_cascade_df1_init_q31(inst, n, np.asarray(q.cmsis).astype(np.int32),
                                            np.zeros(4 * n, dtype=np.int32), q.post_shift)
        return np.asarray(dsp.arm_biquad_cascade_df1_q31(inst, xi.astype(np.int32)), dtype=float) * 2.0 ** -31
    c = np.asarray(q.cmsis).reshape(-1, 5)
    c15 = np.column_stack([c[:, 0], np.zeros(len(c), dtype=np.int64), c[:, 1:]]).ravel()
    inst = dsp.arm_biquad_casd_df1_inst_q15()
    dsp.arm_biquad_cascade_df1_init_q15(inst, n, c15.astype(np.int16), np.zeros(4 * n, dtype=np.int16), q.post_shift)
    return np.asarray(dsp.arm_biquad_cascade_df1_q15(inst, xi.astype(np.int16)), dtype=float) * 2.0 ** -15


def _fixed_scale(sos: np.ndarray, x: np.ndarray) -> float:
    """Input scale that puts the largest stage output (and the input) at half of full scale."""
    peak, v = float(np.max(np.abs(x))), x
    for sec in sos:
        v = scipy.signal.sosfilt(sec[None, :], v)
        peak = max(peak, float(np.max(np.abs(v))))
    return 0.5 / peak


def _worst_section(f: DiscreteFilter, lsb: float) -> str:
    radii = [float(np.max(np.abs(np.roots(s[3:])))) if np.any(s[4:] != 0) else 0.0 for s in f.sos]
    k = int(np.argmax(radii))
    r = radii[k]
    return (f"stage {k} pole radius {r:.6f} (1 - r = {1 - r:.2g}) against a coefficient resolution of "
            f"{lsb:.2g}")


def measure_filter(key: str, f: DiscreteFilter, realisation: str, *, x: np.ndarray | None = None,
                   allow_integrator: bool = False) -> RealisationCheck:
    """Run ``f`` in ``realisation`` on the test signal and compare with float64 ``sosfilt``.

    Parameters
    ----------
    key : str
        Name used in the result and messages (``CFA``...).
    f : DiscreteFilter
        The designed (f64) filter.
    realisation : str
        One of :data:`BOUNDS`.
    x : ndarray, optional
        Test signal (default :func:`test_signal`).
    allow_integrator : bool
        Accept a pole at ``z = 1`` (controllers only).

    Returns
    -------
    RealisationCheck
    """
    if realisation not in BOUNDS:
        raise DualdobInputError(f"unknown realisation {realisation!r}; choose from {', '.join(BOUNDS)}")
    x = test_signal() if x is None else np.asarray(x, dtype=float)
    bound = BOUNDS[realisation]
    sos = np.asarray(f.sos, dtype=float)
    fmt = realisation.split("-")[0]
    try:
        if realisation == "ref32":
            y64 = scipy.signal.sosfilt(sos, x)
            y = reference_filter(reference_coefficients(sos), x, np.float32)
            lsb = 2.0 ** -24
        else:
            q = quantize_filter(f, fmt)
            check_poles(q, f, allow_integrator=allow_integrator)
            lsb = q.coef_lsb
            if fmt in ("f32", "f64"):
                y64 = scipy.signal.sosfilt(sos, x)
                y = _cmsis_float(q, x, "f64" if fmt == "f64" else realisation.split("-")[1])
            else:
                bits = _BITS[fmt]
                xi = np.round(x * _fixed_scale(sos, x) * 2.0 ** bits)
                y64 = scipy.signal.sosfilt(sos, xi * 2.0 ** -bits)
                y = _cmsis_fixed(q, xi)
    except DualdobInputError as exc:
        return RealisationCheck(key, realisation, float("inf"), bound, False, str(exc))
    peak = float(np.max(np.abs(y64)))
    err = float(np.max(np.abs(y - y64)) / peak) if peak > 0 else float(np.max(np.abs(y)))
    ok = bool(np.isfinite(err) and err <= bound)
    return RealisationCheck(key, realisation, err, bound, ok, _worst_section(f, lsb))


@dataclass(frozen=True)
class RealisabilityReport:
    """Verdict of :func:`check_realisable`.

    Attributes
    ----------
    fmt : str
        The firmware format asked for.
    ok : bool
        No measured realisation above its refusal bound (export would write the header;
        realisations between ``bound`` and the refusal bound are warnings, see ``warnings``).
    checks : list of RealisationCheck
    test_signal : str
    """

    fmt: str
    ok: bool
    checks: list[RealisationCheck]
    test_signal: str = TEST_SIGNAL

    @property
    def failures(self) -> list[RealisationCheck]:
        """The checks above their refusal bound."""
        return [c for c in self.checks if c.refused]

    @property
    def warnings(self) -> list[RealisationCheck]:
        """The checks above their bound but within the refusal bound."""
        return [c for c in self.checks if not c.ok and not c.refused]

    @property
    def worst(self) -> RealisationCheck:
        """The check with the largest error relative to its bound."""
        return max(self.checks, key=lambda c: c.error / c.bound)

    def to_dict(self) -> dict[str, Any]:
        return {"format": self.fmt, "ok": self.ok, "test_signal": self.test_signal,
                "checks": [c.to_dict() for c in self.checks]}


def check_realisable(platform: Platform, design: Design, fmt: str = DEFAULT_TARGET, *,
                     discrete: DiscreteDesign | None = None, x: np.ndarray | None = None) -> RealisabilityReport:
    """Would ``dualdob export --firmware-format fmt`` accept ``design``? (the tuner's firmware goal)

    Measures the four observer filters (Cfa, Cfa Ga~, Cfp, Cfp Gp~ D~) in the realisations the
    target runs (:data:`dualdob.firmware.targets.TARGETS`): ``delta-f32`` the header's ``_REF``
    arrays in float32, ``cmsis-f32`` the CMSIS f32 DF2T and DF1 kernels, ``cmsis-f64`` the CMSIS
    f64 DF2T kernel, ``q31``/``q15`` the CMSIS DF1 fixed-point kernels. The other arrays of the
    header are emitted only where they pass, so they do not decide.

    Parameters
    ----------
    platform : Platform
    design : Design
    fmt : str
        A target name (:func:`dualdob.firmware.targets.resolve_target`; ``f32`` and ``ref32``
        are the older names of ``cmsis-f32`` and ``delta-f32``).
    discrete : DiscreteDesign, optional
        Discretisation to use (default :func:`dualdob.discretize.discretize_design`).
    x : ndarray, optional
        Test signal (default :func:`test_signal`).

    Returns
    -------
    RealisabilityReport

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> rep = check_realisable(p, p.design("paper"), "cmsis-f32")
    >>> rep.ok, rep.worst.key, rep.worst.realisation, len(rep.warnings)
    (True, 'CFA_GA', 'f32-df1', 2)
    """
    target = TARGETS[resolve_target(fmt)]
    dd = discrete if discrete is not None else discretize_design(platform, design)
    x = test_signal() if x is None else x
    checks = [measure_filter(key, getattr(dd, attr), r, x=x) for key, attr in _DOB for r in target.realisations]
    return RealisabilityReport(target.name, not any(c.refused for c in checks), checks)


def refusal_line(c: RealisationCheck, *, fmt: str, alternatives: Sequence[RealisationCheck] = ()) -> Worded:
    """One line naming the filter, the realisation, the figure, the reason and the fix (``fmt``: the target).

    The fix names the options of ``tune`` and ``export`` by field (a :class:`~dualdob.errors.Worded`:
    the command line words them with the flags, under any command that shows the line)."""
    fig = f"{c.error:.2g} of the output peak" if np.isfinite(c.error) else "not representable"
    alt = [a for a in alternatives if a.ok and a.key == c.key and a.realisation != c.realisation]
    hint = (f"; the header's {alt[0].realisation} realisation is within {alt[0].error:.1g}" if alt else "")
    other = "q31" if fmt == "q15" else ("cmsis-f64" if fmt == DEFAULT_TARGET else DEFAULT_TARGET)
    return Worded(f"{c.key} ({c.realisation}) differs from float64 by {fig} on {TEST_SIGNAL} "
                  f"(warn above {c.bound:g}, refuse above {REFUSE_FACTOR * c.bound:g}; {c.reason}){hint}; "
                  f"retune with 'dualdob tune {{tune.firmware_format}} {fmt}', export with {{export.firmware_format}} "
                  f"{other}, or pass {{export.on_inexact}} to write it anyway")


def model_pole_refusal(Ga_model: Any, fs_hz: float, fmt: str) -> str | None:
    """Why the target cannot hold ``Cfa Ga~`` whatever ``Cfa`` is, or ``None`` when it can; the
    reason names the target's option by field (``{firmware_format}``), a template for
    :meth:`dualdob.errors.DualdobInputError.on`.

    ``CFA_GA`` holds the observer model's own poles, which no ``Cfa`` moves. Each pole pair
    of ``Ga~`` is mapped by Tustin at ``fs_hz`` (the prewarp of the exported filter moves it
    by far less than the margins here) and its denominator ``z^2 + a1 z + a2`` is checked as
    :func:`dualdob.firmware.quantize.check_poles` does, with the smallest post-shift that holds
    ``a1, a2`` (the most favourable coefficient LSB): when a 1-LSB change of ``a1``/``a2`` can
    reach radius 1 there, no section order or numerator scaling of any design fixes it. Only
    the fixed-point targets can fail this (float32 holds such a pole pair; its accuracy is
    measured on the design itself).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> print(model_pole_refusal(p.Ga_model, 5000.0, "q31"))
    None
    >>> model_pole_refusal(p.Ga_model, 5000.0, "q15").split(":")[0]
    '{firmware_format} q15'
    """
    target = TARGETS[resolve_target(fmt, allow_none=True)] if fmt != "none" else None
    if target is None or target.fmt not in _BITS:
        return None
    bits = _BITS[target.fmt]
    T = 1.0 / fs_hz
    for p in np.roots(np.asarray(Ga_model.den, dtype=float)):
        if p.imag < 0 or abs(p) == 0:
            continue
        z = (1 + p * T / 2) / (1 - p * T / 2)
        a1, a2 = (-2 * z.real, abs(z) ** 2) if p.imag > 0 else (-z.real, 0.0)
        s = 0
        while max(abs(a1), abs(a2)) * 2.0 ** (bits - s) > 2.0 ** bits - 1:
            s += 1
        q = 2.0 ** (s - bits)
        corners = [(a1 + d1, a2 + d2) for d1 in (-q, q) for d2 in ((-q, q) if a2 != 0.0 else (0.0,))]
        reach = max(float(np.max(np.abs(np.roots([1.0, u, v] if v != 0.0 else [1.0, u])))) for u, v in corners)
        if reach >= 1.0:
            f0 = abs(p) / (2 * np.pi)
            return (f"{{firmware_format}} {target.name}: CFA_GA = Cfa Ga~ holds Ga~'s pole pair at {f0:.3g} Hz, "
                    f"pole radius {abs(z):.6f} at {fs_hz:g} Hz, which no Cfa moves; one {target.name} coefficient LSB "
                    f"({q:.2g}) moves it to radius {reach:.5f}: choose {{firmware_format}} q31 or {DEFAULT_TARGET}")
    return None


#: Dampings at which :func:`min_notch_hz` tries the reference notch.
NOTCH_DAMPINGS = (0.1, 0.3, 0.7, 1.5)


@functools.lru_cache(maxsize=32)
def min_notch_hz(fs_hz: float, fmt: str, f_lo_hz: float, f_hi_hz: float, *, points_per_decade: int = 8) -> float:
    """Lowest notch frequency [Hz] whose discretised pole pair the format realises (the tuner's box edge).

    The unit second-order section ``w^2 / (s^2 + 2 xi w s + w^2)`` (Tustin at ``fs_hz``,
    prewarped at ``w``) is measured (:func:`measure_filter`) at each damping of
    :data:`NOTCH_DAMPINGS` on a log lattice of ``points_per_decade`` from ``f_lo_hz`` to
    ``f_hi_hz``; the result is the lowest lattice frequency from which three consecutive
    frequencies pass the refusal bound at every damping (the error is not monotonic in ``f``:
    it depends on how the coefficients round). A notch below it puts the target's kernels of
    ``CFA`` past the refusal level of export; the final check of the design still measures
    the real filters. ``fmt`` is a target (:mod:`dualdob.firmware.targets`); ``f_lo_hz`` when
    every lattice point passes (or ``fmt`` is ``"none"`` or ``"delta-f32"``).

    Examples
    --------
    >>> 3.0 < min_notch_hz(5000.0, "cmsis-f32", 0.5, 500.0) < 12.0
    True
    """

    name = resolve_target(fmt, allow_none=True)
    if name in ("none", "delta-f32"):   # the delta-form _REF holds every notch down to the band (<= 2e-6)
        return float(f_lo_hz)
    n = max(2, int(np.ceil(np.log10(f_hi_hz / f_lo_hz) * points_per_decade)) + 1)
    f = np.geomspace(f_lo_hz, f_hi_hz, n)
    real = TARGETS[name].realisations
    x = test_signal()
    run = 0
    for i, fi in enumerate(f):   # upwards; stop at the third consecutive pass
        w = 2 * np.pi * fi
        good = True
        for xi in NOTCH_DAMPINGS:
            d = discretize(Rational(np.array([w * w]), np.array([1.0, 2 * xi * w, w * w])), fs_hz, prewarp_hz=fi,
                           name="notch")
            if any(measure_filter("notch", d, r, x=x).refused for r in real):
                good = False
                break
        run = run + 1 if good else 0
        if run == 3:
            return float(f[i - 2])
    return float(f_hi_hz)
