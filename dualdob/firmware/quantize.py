r"""Coefficient formats of the firmware export and their checks.

Formats (CMSIS-DSP conventions, DESIGN.md §8):

``f64``
    The canonical scipy sections, unchanged (``{PREFIX}_{F}_SOS`` in the header).
``f32``
    ``{b0, b1, b2, -a1, -a2}`` per stage rounded to IEEE single precision, for
    ``arm_biquad_cascade_df2T_f32`` / ``arm_biquad_cascade_df1_f32``.
``q31``
    Same layout as integers ``round(c 2^(31 - s))`` with one post-shift ``s >= 0`` per
    cascade (the smallest that fits every coefficient in ``[-1, 1)`` after the
    ``2^-s`` scaling), for ``arm_biquad_cascade_df1_q31``. The kernel shifts its
    accumulator left by ``s``, undoing the scaling. ``0 <= s <= 31``.
``q15``
    ``{b0, 0, b1, b2, -a1, -a2}`` per stage, ``round(c 2^(15 - s))``, ``0 <= s <= 15``,
    for ``arm_biquad_cascade_df1_q15``.

A coefficient *overflows* the format when even the largest post-shift cannot hold it
(``|c| >= 2^31`` in q31, ``|c| >= 2^15`` in q15, beyond ``FLT_MAX`` in f32):
:class:`CoefficientOverflowError`.

Pole check (:func:`check_poles`). A section is *unstable* when a pole of the designed
(f64) section has radius ``>= 1`` (:class:`SectionStabilityError`). It is *too close to
the unit circle for the format* when a change of its exported denominator coefficients
``a1, a2`` by one LSB of that format (``2^(s-31)`` in q31, ``2^(s-15)`` in q15, one
float32 ulp of each coefficient in f32) can put a pole on or outside the unit circle:
the worst radius over the corners ``(a1 +- q, a2 +- q)`` (first-order sections:
``a1 +- q``) must stay below 1. The exported coefficients themselves are always
checked too.

Fixed-point arithmetic error bound (:func:`fixed_point_error_bound`). The CMSIS DF1 q31
and q15 kernels keep full products in a 64-bit accumulator and round only once per stage:
the accumulator is shifted right and truncated to the output word, an error
``r_k in (-LSB, 0]`` (``LSB = 2^-31`` or ``2^-15``) added to stage ``k``'s output *and
fed back* in that stage's recursion. With the same quantised coefficients and the same
(quantised) input, the difference between the kernel's output and exact arithmetic is
therefore ``e = sum_k t_k * r_k`` where ``t_k`` is the impulse response from stage ``k``'s
output to the cascade output, ``T_k(z) = (1 / A_k(z)) prod_{j > k} H_j(z)``, so

    |e[n]| <= LSB * sum_k ||t_k||_1,

provided no stage output saturates or wraps. The ``l1`` norms are evaluated on impulse
responses run until their tail is below ``1e-13`` of their peak.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.signal

from dualdob.discretize import DiscreteDesign, DiscreteFilter
from dualdob.errors import DualdobInputError, UnstableDesignError

from .realization import reference_coefficients, reference_sos

__all__ = [
    "FORMATS",
    "FixedPointFormat",
    "QuantizedFilter",
    "CoefficientOverflowError",
    "SectionStabilityError",
    "UnsupportedFormatError",
    "parse_formats",
    "quantize_filter",
    "quantized_design",
    "check_poles",
    "stage_l1_gains",
    "fixed_point_error_bound",
    "float32_error_bound",
]

FORMATS = ("f64", "f32", "q31", "q15")


class CoefficientOverflowError(DualdobInputError):
    """A coefficient does not fit the chosen number format."""


class SectionStabilityError(UnstableDesignError):
    """A section is unstable, or too close to the unit circle for the chosen format."""


class UnsupportedFormatError(DualdobInputError):
    """An export format name that is not one of :data:`FORMATS`."""


@dataclass(frozen=True)
class FixedPointFormat:
    """A CMSIS fixed-point coefficient format.

    Attributes
    ----------
    name : str
    bits : int
        Fraction bits of the word (31 or 15).
    max_postshift : int
        Largest post-shift the kernel supports.
    """

    name: str
    bits: int
    max_postshift: int

    @property
    def lsb(self) -> float:
        """Signal LSB ``2^-bits``."""
        return 2.0 ** -self.bits


_FIXED = {"q31": FixedPointFormat("q31", 31, 31), "q15": FixedPointFormat("q15", 15, 15)}


@dataclass(frozen=True)
class QuantizedFilter:
    """One filter in one format, exactly as exported.

    Attributes
    ----------
    filter : DiscreteFilter
        The filter with its sections replaced by the exported values (post-shift undone).
    fmt : str
    cmsis : ndarray
        The CMSIS coefficient array (float64 holding float32 values for f32, int64 for
        q31/q15; f64 gives the f32 layout in double precision).
    post_shift : int
        CMSIS ``postShift`` (0 for floating formats).
    coef_lsb : float
        Coefficient LSB in real units (q31: ``2^(s-31)``, q15: ``2^(s-15)``; f32: the largest
        ulp among the denominator coefficients; f64: ``2^-52``).
    """

    filter: DiscreteFilter
    fmt: str
    cmsis: np.ndarray
    post_shift: int
    coef_lsb: float

    @property
    def num_stages(self) -> int:
        """Number of sections."""
        return int(self.filter.sos.shape[0])


def parse_formats(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """``"f32,q31"`` -> ``("f32", "q31")``; raises :class:`UnsupportedFormatError`.

    ``"ref32"`` (export only) names the header's ``_REF`` realisation in float32 as the firmware
    target: the CMSIS f32 arrays that fail their check are then left out instead of refused."""
    parts = [p.strip().lower() for p in (text.split(",") if isinstance(text, str) else text)]
    parts = [p for p in parts if p]
    if not parts:
        raise UnsupportedFormatError.on("formats", f"empty list; choose from {','.join(FORMATS)}")
    out: list[str] = []
    allowed = FORMATS + ("ref32",)   # ref32: the _REF realisation in float32 as the target (export)
    for p in parts:
        if p not in allowed:
            raise UnsupportedFormatError.on("formats", f"unsupported format {p!r}; choose from {','.join(allowed)}")
        if p not in out:
            out.append(p)
    return tuple(out)


def _cmsis_layout(sos: np.ndarray) -> np.ndarray:
    """``{b0, b1, b2, -a1, -a2}`` per stage (float64)."""
    sos = np.asarray(sos, dtype=float)
    return np.column_stack([sos[:, 0], sos[:, 1], sos[:, 2], -sos[:, 4], -sos[:, 5]]).ravel()


def _sos_from_cmsis(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=float).reshape(-1, 5)
    return np.column_stack([c[:, 0], c[:, 1], c[:, 2], np.ones(len(c)), -c[:, 3], -c[:, 4]])


def _check_normalised(f: DiscreteFilter) -> np.ndarray:
    sos = np.asarray(f.sos, dtype=float)
    if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] < 1:
        raise DualdobInputError(f"{f.name}: sections must have shape (n, 6), got {sos.shape}")
    if not np.all(np.isfinite(sos)):
        raise CoefficientOverflowError(f"{f.name}: non-finite coefficient in its sections; check the design")
    if not np.allclose(sos[:, 3], 1.0, rtol=0, atol=1e-12):
        sos = sos / sos[:, 3:4]
    return sos


def quantize_filter(f: DiscreteFilter, fmt: str) -> QuantizedFilter:
    """Round ``f``'s sections to ``fmt`` as the header exports them.

    Raises
    ------
    UnsupportedFormatError, CoefficientOverflowError
    """
    if fmt not in FORMATS:
        raise UnsupportedFormatError(f"unsupported format {fmt!r}; choose from {','.join(FORMATS)}")
    sos = _check_normalised(f)
    c = _cmsis_layout(sos)
    if fmt == "f64":
        return QuantizedFilter(replace(f, sos=sos.copy()), fmt, c, 0, 2.0 ** -52)
    if fmt == "f32":
        fmax = float(np.finfo(np.float32).max)
        if np.max(np.abs(c)) > fmax:
            i = int(np.argmax(np.abs(c)))
            raise CoefficientOverflowError(
                f"{f.name}: coefficient {c[i]:.4g} (stage {i // 5}) overflows float32; rescale the design")
        c32 = c.astype(np.float32).astype(float).reshape(-1, 5)
        for k in range(len(c32)):  # keep a controller's integrator exact (see _keep_integrators)
            if _integrator_section(-c[5 * k + 3], -c[5 * k + 4]):
                c3 = float(np.float32(1.0 - c32[k, 4]))
                if 1.0 - c3 - c32[k, 4] == 0.0:
                    c32[k, 3] = c3
        c32 = c32.ravel()
        lsb = float(np.max(np.spacing(np.abs(c32.reshape(-1, 5)[:, 3:]).astype(np.float32))))
        return QuantizedFilter(replace(f, sos=_sos_from_cmsis(c32)), fmt, c32, 0, lsb)
    q = _FIXED[fmt]
    s = 0
    while s <= q.max_postshift:
        ints = np.round(c * 2.0 ** (q.bits - s))
        if np.all(ints <= 2.0 ** q.bits - 1) and np.all(ints >= -(2.0 ** q.bits)):
            break
        s += 1
    else:
        i = int(np.argmax(np.abs(c)))
        raise CoefficientOverflowError(
            f"{f.name}: coefficient {c[i]:.6g} (stage {i // 5}) overflows {fmt} even with the largest post-shift "
            f"{q.max_postshift} (|c| must be < 2^{q.max_postshift}); use f32, or rescale the signals of this filter")
    ints = _keep_unit_zeros(c, ints.astype(np.int64), 2.0 ** q.bits)
    ints = _keep_integrators(c, ints, 2 ** (q.bits - s), 2.0 ** q.bits)
    eff = ints.astype(float) * 2.0 ** (s - q.bits)
    return QuantizedFilter(replace(f, sos=_sos_from_cmsis(eff)), fmt, ints, s, 2.0 ** (s - q.bits))


def _keep_unit_zeros(c: np.ndarray, ints: np.ndarray, full: float) -> np.ndarray:
    """Keep zeros at ``z = 1`` (``b0 + b1 + b2 = 0``) and ``z = -1`` (``b0 - b1 + b2 = 0``) exact.

    Rounding each coefficient on its own moves such zeros off the unit circle; for a
    differentiating section (the zero of Cfp at s = 0, the s^2 of Ga~) that turns a zero
    DC gain into a small bias. The middle coefficient is set from the rounded outer ones
    instead (an integer, so the zero stays exact), when it still fits the word.
    """
    c = c.reshape(-1, 5)
    out = ints.reshape(-1, 5).copy()
    for k, (b0, b1, b2) in enumerate(c[:, :3]):
        m = max(abs(b0), abs(b1), abs(b2))
        if m == 0:
            continue
        at_one = abs(b0 + b1 + b2) <= 1e-9 * m
        at_minus = abs(b0 - b1 + b2) <= 1e-9 * m
        i0, i2 = int(out[k, 0]), int(out[k, 2])
        if at_one and at_minus:
            new = (i0, 0, -i0)
        elif at_one:
            new = (i0, -(i0 + i2), i2)
        elif at_minus:
            new = (i0, i0 + i2, i2)
        else:
            continue
        if all(-full <= v <= full - 1 for v in new):
            out[k, :3] = new
    return out.ravel()


def _keep_integrators(c: np.ndarray, ints: np.ndarray, one: int, full: float) -> np.ndarray:
    """Keep a pole at ``z = 1`` exact: ``-a1 = 1 + a2`` set from the rounded ``a2`` (``one`` = 1.0)."""
    c = c.reshape(-1, 5)
    out = ints.reshape(-1, 5).copy()
    for k in range(len(c)):
        if _integrator_section(-c[k, 3], -c[k, 4]):
            new = one - int(out[k, 4])  # CMSIS: c3 = -a1 = 1 + a2 = 1 - c4
            if -full <= new <= full - 1:
                out[k, 3] = new
    return out.ravel()


def _max_root_radius(a1: float, a2: float) -> float:
    r = np.roots([1.0, a1, a2]) if a2 != 0.0 else np.array([-a1])
    return float(np.max(np.abs(r)))


def _integrator_section(a1: float, a2: float, tol: float = 1e-9) -> bool:
    """True when ``z^2 + a1 z + a2`` (or ``z + a1``) has a pole at ``z = 1`` and the other inside."""
    if abs(1.0 + a1 + a2) > tol:
        return False
    return abs(a2) < 1.0 - tol  # other root = a2 (first order: a2 = 0)


def _why_not(qf: QuantizedFilter, a1: float, a2: float) -> str:
    """Whether a smaller post-shift (rescaling the numerators) would help, for the error message."""
    if qf.fmt not in _FIXED:
        return "the pole pair is too sensitive for float32"
    bits = _FIXED[qf.fmt].bits
    s_den = 0
    while max(abs(a1), abs(a2)) * 2.0 ** (bits - s_den) > 2.0 ** bits - 1:
        s_den += 1
    q_min = 2.0 ** (s_den - bits)
    corners = [(a1 + d1, a2 + d2) for d1 in (-q_min, q_min) for d2 in ((-q_min, q_min) if a2 != 0.0 else (0.0,))]
    r_min = max(_max_root_radius(x, y) for x, y in corners)
    if r_min >= 1.0:
        return (f"even the smallest post-shift {s_den} that holds a1, a2 (LSB {q_min:.3g}) reaches {r_min:.6g}: "
                f"no section order or numerator scaling fixes this with the direct-form CMSIS kernels")
    return (f"the post-shift {qf.post_shift} is forced by the numerator gain; scaled down to post-shift {s_den} "
            f"it would pass (radius {r_min:.6g}), but that needs a gain stage outside the cascade")


def check_poles(qf: QuantizedFilter, original: DiscreteFilter | None = None, *,
                allow_integrator: bool = False) -> float:
    """Check the pole radii of ``qf`` (module docstring); return the worst radius found.

    Parameters
    ----------
    qf : QuantizedFilter
    original : DiscreteFilter, optional
        The designed filter, checked for poles with radius >= 1.
    allow_integrator : bool
        Accept one pole exactly at ``z = 1`` per section (a controller's integrator, kept
        exact by :func:`quantize_filter`); the section's other pole is still checked.
        Observer filters never allow it.

    Raises
    ------
    SectionStabilityError
    """
    name, fmt = qf.filter.name, qf.fmt
    if original is not None:
        for k, sec in enumerate(_check_normalised(original)):
            r = _max_root_radius(sec[4], sec[5])
            if r >= 1.0 - 1e-12 and not (allow_integrator and _integrator_section(sec[4], sec[5])):
                raise SectionStabilityError(
                    f"{name}: stage {k} has a pole at radius {r:.6g} >= 1 (unstable); the filter must be stable to be exported")
    worst = 0.0
    q = qf.coef_lsb
    # an exact integrator is accepted only where the design has one: a leaky integrator
    # (e.g. Cv's pole at 0.9998) rounded onto z = 1 is a change of the controller, refused
    designed = (_check_normalised(original) if original is not None else None)
    for k, sec in enumerate(qf.filter.sos):
        a1, a2 = float(sec[4]), float(sec[5])
        has_int = designed is None or _integrator_section(designed[k, 4], designed[k, 5])
        if (allow_integrator and has_int and abs(1.0 + a1 + a2) <= (1e-12 if fmt == "f64" else 0.0)
                and abs(a2) < 1.0):
            rw = abs(a2) + q if a2 != 0.0 else 0.0  # the integrator is exact; check the other pole
            worst = max(worst, 1.0)
            if rw >= 1.0:
                raise SectionStabilityError(
                    f"{name}: stage {k}: the pole beside the integrator (radius {abs(a2):.6g}) is too close to the "
                    f"unit circle for {fmt} (1 LSB = {q:.3g}); use a wider format (q31, cmsis-f32 or delta-f32) for this filter")
            continue
        r0 = _max_root_radius(a1, a2)
        da1, da2 = (a1, a2) if designed is None else (float(designed[k, 4]), float(designed[k, 5]))
        rd = _max_root_radius(da1, da2)
        corners = [(a1 + d1, a2 + d2) for d1 in (-q, q) for d2 in ((-q, q) if a2 != 0.0 else (0.0,))]
        rw = max([r0] + [_max_root_radius(x, y) for x, y in corners])
        worst = max(worst, rw)
        if r0 >= 1.0 or rw >= 1.0:
            raise SectionStabilityError(
                f"{name}: stage {k} pole radius {rd:.6g} is too close to the unit circle for {fmt} "
                f"(1 - r = {1 - rd:.2g}; a 1-LSB change of a1/a2, {q:.3g}, reaches radius {rw:.6g}; "
                f"{_why_not(qf, da1, da2)}); use a wider format (q31, cmsis-f32 or delta-f32) for this filter")
    return worst


def quantized_design(dd: DiscreteDesign, fmt: str, *, only: "tuple[str, ...] | list[str] | None" = None) -> DiscreteDesign:
    """The same filters with coefficients exactly as exported in ``fmt``.

    ``f32``: the CMSIS f32 arrays (float32-rounded direct-form coefficients); ``ref32``: the
    C reference's ``_REF`` coefficients rounded to float (what the header's DOB steps run in
    the default float build); ``q31``/``q15``: the integer coefficients with the post-shift
    scaling undone. Use it to simulate what the firmware computes (coefficient
    quantisation only; arithmetic rounding is bounded by :func:`fixed_point_error_bound`).

    Parameters
    ----------
    dd : DiscreteDesign
    fmt : {"f64", "f32", "ref32", "q31", "q15"}
    only : sequence of str, optional
        Attribute names (e.g. ``("Cfa", "CfaGa", "Cfp", "CfpGp")``) to quantise and check;
        the others are returned unchanged. Default: all seven filters.

    Raises
    ------
    UnsupportedFormatError, CoefficientOverflowError, SectionStabilityError
    """
    out = {}
    keys = ("Ca", "Cv", "Cfa", "CfaGa", "Cp", "Cfp", "CfpGp")
    if only is not None:
        bad = [k for k in only if k not in keys]
        if bad:
            raise DualdobInputError(f"quantized_design: unknown filter {bad[0]!r}; choose from {', '.join(keys)}")
    for key in keys:
        f = getattr(dd, key)
        if only is not None and key not in only:
            out[key] = f
            continue
        if fmt == "ref32":
            out[key] = _reference_float_filter(f, allow_integrator=key in ("Ca", "Cv", "Cp"))
            continue
        qf = quantize_filter(f, fmt)
        check_poles(qf, f, allow_integrator=key in ("Ca", "Cv", "Cp"))
        out[key] = qf.filter
    return DiscreteDesign(**out)


def _reference_float_filter(f: DiscreteFilter, *, allow_integrator: bool) -> DiscreteFilter:
    """``f`` as the C reference runs it in float: its ``_REF`` coefficients rounded to float32."""

    sos = _check_normalised(f)
    for k, sec in enumerate(sos):
        r = _max_root_radius(sec[4], sec[5])
        if r >= 1.0 - 1e-12 and not (allow_integrator and _integrator_section(sec[4], sec[5])):
            raise SectionStabilityError(f"{f.name}: stage {k} has a pole at radius {r:.6g} >= 1 (unstable)")
    q = reference_sos(reference_coefficients(sos).astype(np.float32).astype(float))
    for k, sec in enumerate(q):
        r = _max_root_radius(sec[4], sec[5])
        if r > 1.0 or (r == 1.0 and not allow_integrator):
            raise SectionStabilityError(f"{f.name}: stage {k} reaches pole radius {r:.9g} in float; use f64")
    return replace(f, sos=q)


def _impulse(sos: np.ndarray, *, max_len: int = 1 << 18) -> np.ndarray:
    """Impulse response of ``sos`` until its tail is negligible (or ``max_len`` samples)."""
    r = max((_max_root_radius(s[4], s[5]) for s in sos), default=0.0)
    n = 64 if r <= 0 else int(min(max_len, max(64, np.ceil(np.log(1e-13) / np.log(min(r, 1 - 1e-9))) + 64)))
    x = np.zeros(n)
    x[0] = 1.0
    return scipy.signal.sosfilt(sos, x)


def stage_l1_gains(sos: np.ndarray) -> np.ndarray:
    """``||h_{1..k}||_1``: l1 gain from the cascade input to each stage's output.

    An input with ``|x| <= 1 / max_k`` of these cannot make any stage output exceed 1
    (no saturation / wrap in fixed point).
    """
    sos = np.asarray(sos, dtype=float)
    return np.array([np.sum(np.abs(_impulse(sos[: k + 1]))) for k in range(len(sos))])


def fixed_point_error_bound(qf: QuantizedFilter) -> float:
    """Worst-case output error of the CMSIS DF1 kernel vs exact arithmetic [output units].

    ``LSB * sum_k ||t_k||_1`` with ``t_k`` the response from stage ``k``'s output rounding
    to the cascade output (derivation in the module docstring). Floating formats: 0.
    """
    if qf.fmt not in _FIXED:
        return 0.0
    lsb = _FIXED[qf.fmt].lsb
    sos = qf.filter.sos
    total = 0.0
    for k in range(len(sos)):
        rec = np.array([[1.0, 0.0, 0.0, 1.0, sos[k, 4], sos[k, 5]]])
        t = np.vstack([rec, sos[k + 1:]])
        total += float(np.sum(np.abs(_impulse(t))))
    return lsb * total


def float32_error_bound(qf: QuantizedFilter, x: np.ndarray) -> float:
    """First-order bound of the float32 DF2T/DF1 arithmetic error for input ``x`` [output units].

    Every float32 operation rounds with a relative error ``<= u = 2^-24``. In stage ``k``
    the rounded quantities are the products and sums forming ``y_k`` and the two states,
    each bounded in magnitude by ``S_k = (|b0|+|b1|+|b2|) max|x_k| + (1+|a1|+|a2|) max|y_k|``
    (``x_k``, ``y_k``: the stage's input and output, computed in float64). Eight roundings
    per stage enter the stage's recursion and reach the output through ``t_k`` (as in
    :func:`fixed_point_error_bound`), so to first order in ``u``

        |e| <= u (max|x| ||h||_1 + sum_k 8 S_k ||t_k||_1),

    the first term being the rounding of the input to float32. This is a worst-case bound
    (the errors are assumed to add coherently); observed errors are typically 10-100x smaller.
    """
    u = 2.0 ** -24
    sos = np.asarray(qf.filter.sos, dtype=float)
    x = np.asarray(x, dtype=float)
    total = float(np.max(np.abs(x))) * float(np.sum(np.abs(_impulse(sos))))
    xk = x
    for k in range(len(sos)):
        yk = scipy.signal.sosfilt(sos[k:k + 1], xk)
        s_k = float(np.sum(np.abs(sos[k, :3])) * np.max(np.abs(xk))
                    + (1.0 + abs(sos[k, 4]) + abs(sos[k, 5])) * np.max(np.abs(yk)))
        rec = np.array([[1.0, 0.0, 0.0, 1.0, sos[k, 4], sos[k, 5]]])
        total += 8.0 * s_k * float(np.sum(np.abs(_impulse(np.vstack([rec, sos[k + 1:]])))))
        xk = yk
    return u * total
