"""Firmware export of a design: C header (CMSIS-DSP layouts + C99 reference) and JSON.

Filters exported (name in the header -> :class:`~dualdob.discretize.DiscreteDesign` field):
``CFA`` -> ``Cfa``, ``CFA_GA`` -> ``CfaGa`` (fast rate); ``CFP`` -> ``Cfp``, ``CFP_GP`` ->
``CfpGp`` (CCD rate; the model delay ``D~`` is ``{PREFIX}_CFP_GP_DELAY_FRAMES``); with
``include_controllers`` also ``CA``, ``CV`` (fast) and ``CP`` (CCD).

The f64 sections (``_SOS``) and the C reference's ``_REF`` arrays are always written, the
f32 CMSIS arrays (``_CMSIS_F32``) by default; ``formats`` adds ``q31`` and/or ``q15``, and the
target (:mod:`dualdob.firmware.targets`, default ``delta-f32``: the ``_REF`` arrays in float)
adds its own array (``_CMSIS_F64`` for ``cmsis-f64``). The target's realisation is measured
and refused above its bound (:mod:`dualdob.firmware.realisability`); every other CMSIS array
is emitted where it passes its checks (coefficient overflow, pole radius, measured accuracy)
and left out, named, where it does not, so every array in a header is usable.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from dualdob import __version__
from dualdob.discretize import DiscreteDesign, DiscreteFilter, discretize_design
from dualdob.errors import DualdobInputError, DualdobWarning, Worded, collect_warnings
from dualdob.lti import Rational
from dualdob.platform import Design, Platform

from .creference import render_reference
from .quantize import (
    QuantizedFilter,
    SectionStabilityError,
    check_poles,
    fixed_point_error_bound,
    parse_formats,
    quantize_filter,
    stage_l1_gains,
)
from .realisability import (
    REFUSE_FACTOR,
    TEST_SIGNAL,
    InexactRealisationError,
    RealisationCheck,
    measure_filter,
    model_pole_refusal,
    refusal_line,
    test_signal,
)
from .realization import REF_COEFS_PER_STAGE, REF_STATE_PER_STAGE, reference_coefficients, reference_sos
from .targets import DEFAULT_TARGET, TARGETS, FirmwareTarget, resolve_target

__all__ = [
    "FIRMWARE_SCHEMA",
    "FIRMWARE_VERSION",
    "DOB_FILTERS",
    "CONTROLLER_FILTERS",
    "SIGN_CONVENTION",
    "PrefixError",
    "ExportedFilter",
    "FirmwareExport",
    "check_prefix",
    "advanced_sections",
    "advanced_sos",
    "build_export",
    "judge_realisations",
    "export_notes",
    "export_header",
    "export_json",
    "export_to_json",
]

FIRMWARE_SCHEMA = "dualdob.firmware"
FIRMWARE_VERSION = 1
DOB_FILTERS = (("CFA", "Cfa"), ("CFA_GA", "CfaGa"), ("CFP", "Cfp"), ("CFP_GP", "CfpGp"))
CONTROLLER_FILTERS = (("CA", "Ca"), ("CV", "Cv"), ("CP", "Cp"))
SIGN_CONVENTION = (
    "d_a = a_m - Ga~ u;  u = Ca (r_a - a_m) - Cfa d_a = Ca (r_a - a_m) - [Cfa a_m - (Cfa Ga~) u].  "
    "d_p = th_m - Gp~ D~ v;  v = Cp (th_ref - th_m) - Cfp d_p = Cp (th_ref - th_m) - [Cfp th_m - (Cfp Gp~) D~ v].  "
    "r_a = Cv (v - w_m).  The DOB outputs are SUBTRACTED from the controller outputs."
)
_C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
    "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return",
    "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void",
    "volatile", "while",
}


class PrefixError(DualdobInputError):
    """The ``--prefix`` is not usable as a C identifier prefix."""


def check_prefix(prefix: str) -> str:
    """Return ``prefix`` if it is a C identifier that is not reserved; raise otherwise.

    Raises
    ------
    PrefixError
    """
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix or ""):
        raise PrefixError.on(None, f"{{prefix}} {prefix!r} is not a C identifier; use letters, digits and '_' "
                             f"starting with a letter, e.g. DUALDOB")
    if prefix.startswith("__") or re.match(r"_[A-Z]", prefix) or prefix.lower() in _C_KEYWORDS:
        raise PrefixError.on(None, f"{{prefix}} {prefix!r} is reserved in C; use e.g. DUALDOB")
    return prefix


@dataclass(frozen=True)
class ExportedFilter:
    """One filter with all its exported formats.

    Attributes
    ----------
    key : str
        Header name (``CFA`` ...).
    filter : DiscreteFilter
        The designed (f64) filter.
    formats : dict of str -> QuantizedFilter
        ``"f64"``, ``"f32"`` and the requested fixed-point formats (those the filter's
        coefficients or poles do not fit are in ``left_out`` instead).
    worst_radius : dict of str -> float
        Worst pole radius found by the 1-LSB check, per format.
    response_error : dict of str -> float
        ``max |H_q - H| / max |H|`` on 512 points in (0, fs/2) per format (coefficient
        quantisation only); key ``"ref32"``: the ``_REF`` coefficients rounded to float.
    error_bound : dict of str -> float
        Arithmetic-rounding bound of the CMSIS DF1 kernel for fixed-point formats
        [output units, for the format's unit-range signals].
    l1_gains : ndarray
        l1 gain from the input to each stage's output (f64 sections).
    measured : dict of str -> RealisationCheck
        Each written realisation run on the test signal against float64
        (:mod:`dualdob.firmware.realisability`), keyed by realisation.
    left_out : dict of str -> str
        Formats whose CMSIS array is not written for this filter, with the reason (one line).
    """

    key: str
    filter: DiscreteFilter
    formats: dict[str, QuantizedFilter]
    worst_radius: dict[str, float]
    response_error: dict[str, float]
    error_bound: dict[str, float]
    l1_gains: np.ndarray
    measured: dict[str, RealisationCheck] = field(default_factory=dict)
    left_out: dict[str, str] = field(default_factory=dict)

    @property
    def num_stages(self) -> int:
        """Number of sections."""
        return int(self.filter.sos.shape[0])


@dataclass(frozen=True)
class FirmwareExport:
    """Everything the header/JSON writers need.

    Attributes
    ----------
    platform, design : the inputs
    discrete : DiscreteDesign
    filters : list of ExportedFilter
    formats : tuple of str
        Formats written (always contains ``"f64"`` and ``"f32"``).
    prefix : str
    header_text : str
        The C header (empty until rendered by :func:`export_header`).
    warnings : tuple of str
        The :class:`~dualdob.errors.DualdobWarning` messages of :func:`judge_realisations`, in
        filter order: one per realisation above its bound (and, with ``on_inexact="warn"``, above
        the refusal bound), one per filter whose CMSIS f32 arrays are left out. They are recorded
        here, not raised to the caller (the command line prints them from here; the JSON carries
        them).
    target : str
        The firmware target (:data:`dualdob.firmware.targets.TARGETS`), whose realisation decides.
    omitted : dict of str -> tuple of str
        Filters some of whose CMSIS arrays (``f32``: ``_CMSIS_F32`` and ``_ADV_CMSIS_F32``;
        ``q31``, ``q15``) failed their check and are left out of the header and the JSON: filter
        key -> formats left out.
    """

    platform: Platform
    design: Design
    discrete: DiscreteDesign
    filters: list[ExportedFilter]
    formats: tuple[str, ...]
    prefix: str = "DUALDOB"
    header_text: str = ""
    warnings: tuple[str, ...] = ()
    target: str = DEFAULT_TARGET
    omitted: dict[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def source_text(self) -> str:
        """No separate .c file is needed (everything is ``static const``/``static inline``)."""
        return ""

    def get(self, key: str) -> ExportedFilter:
        """The exported filter named ``key`` (``"CFA"``...)."""
        for f in self.filters:
            if f.key == key:
                return f
        raise KeyError(key)


def _relative_response_error(ref: DiscreteFilter, q: DiscreteFilter) -> float:
    f = np.linspace(0.0, 0.5 * ref.fs_hz, 513)[1:]
    h0, h1 = ref.response(f), q.response(f)
    peak = float(np.max(np.abs(h0)))
    return float(np.max(np.abs(h1 - h0)) / peak) if peak > 0 else 0.0


def _check_policy(on_inexact: str) -> None:
    if on_inexact not in ("refuse", "warn"):
        raise DualdobInputError(f"on_inexact must be 'refuse' or 'warn', got {on_inexact!r}")


def _realisations(allf: Sequence[str], target: FirmwareTarget) -> tuple[str, ...]:
    """Realisations measured for the written formats: the f32 kernels and ``_REF`` always."""
    out = ["f32-df2T", "f32-df1", "ref32"] + [f for f in ("q31", "q15") if f in allf]
    return tuple(out + [r for r in target.realisations if r not in out])


def build_export(platform: Platform, design: Design, *, formats: Sequence[str] | str = ("f32", "q31"),
                 include_controllers: bool = False, prefix: str = "DUALDOB",
                 discrete: DiscreteDesign | None = None, on_inexact: str = "refuse",
                 target: str = DEFAULT_TARGET) -> FirmwareExport:
    """Discretise, quantise and check every exported filter, and measure every realisation.

    Each written realisation (f32 CMSIS DF2T and DF1, the ``_REF`` reference in float, the
    requested q31/q15 CMSIS kernels and the target's own) is run on the test signal of
    :mod:`dualdob.firmware.realisability` against float64 ``sosfilt``.

    Parameters
    ----------
    on_inexact : {"refuse", "warn"}
        The target's realisation above the refusal bound: raise (default), or only warn
        (:func:`judge_realisations`).
    target : str
        The firmware target (:data:`dualdob.firmware.targets.TARGETS`, default ``delta-f32``).
        Its format is added to ``formats``; ``"ref32"`` in ``formats`` (the older spelling)
        means ``target="delta-f32"``.

    Returns
    -------
    FirmwareExport
        Its ``warnings`` are the DualdobWarnings raised while judging the realisations
        (recorded with :func:`~dualdob.errors.collect_warnings`, so they do not reach the caller
        a second time).

    Raises
    ------
    UnsupportedFormatError, CoefficientOverflowError, SectionStabilityError, PrefixError,
    InexactRealisationError
        The target's array (or the f64 sections) cannot hold a filter, or its realisation is
        above the refusal bound.
    """
    _check_policy(on_inexact)
    check_prefix(prefix)
    fmts = parse_formats(formats)
    tgt = TARGETS[resolve_target("delta-f32" if "ref32" in fmts else target)]
    extra = [f for f in fmts if f not in ("f64", "f32", "ref32")] + ([tgt.fmt] if tgt.fmt in ("q31", "q15") else [])
    allf = tuple(["f64", "f32"] + list(dict.fromkeys(extra)))
    why = model_pole_refusal(design.Ga_model if design.Ga_model is not None else platform.Ga_model,
                             platform.rates.fast_hz, tgt.name)
    if why is not None:   # CFA_GA holds Ga~'s poles: no design fixes it, so say that rather than a stage
        raise SectionStabilityError.on(None, why)
    dd = discrete if discrete is not None else discretize_design(platform, design)
    x = test_signal()
    names = list(DOB_FILTERS) + (list(CONTROLLER_FILTERS) if include_controllers else [])
    out: list[ExportedFilter] = []
    for key, attr in names:
        f = getattr(dd, attr)
        ctrl = (key, attr) in CONTROLLER_FILTERS
        qs, wr, re_, eb, left = {}, {}, {}, {}, {}
        for fmt in allf:
            try:
                q = quantize_filter(f, fmt)
                wr[fmt] = check_poles(q, f, allow_integrator=ctrl)
            except DualdobInputError as exc:
                if fmt == "f64" or fmt == tgt.fmt:
                    fix = (f"; export with {{firmware_format}} q31 or {DEFAULT_TARGET}" if fmt == tgt.fmt else "")
                    raise type(exc).on(None, f"{key} ({fmt}): {exc.template}{fix}") from None
                left[fmt] = str(exc)
                continue
            qs[fmt] = q
            re_[fmt] = _relative_response_error(f, q.filter)
            eb[fmt] = fixed_point_error_bound(q)
        ref32 = reference_coefficients(f.sos).astype(np.float32).astype(float)
        re_["ref32"] = _relative_response_error(f, replace(f, sos=reference_sos(ref32)))
        meas = {r: measure_filter(key, f, r, x=x, allow_integrator=ctrl) for r in _realisations(allf, tgt)
                if _format_of(r) not in left}
        out.append(ExportedFilter(key, f, qs, wr, re_, eb, stage_l1_gains(f.sos), meas, left))
    # judged after every filter is measured, so a format that cannot hold a filter at all (the
    # pole check above) is reported before any realisation's figure
    with collect_warnings() as warned:
        omitted = {}
        for ef in out:
            gone = judge_realisations(ef, on_inexact=on_inexact, target=tgt.name)
            if gone:
                omitted[ef.key] = gone
    return FirmwareExport(platform, design, dd, out, allf, prefix, warnings=tuple(warned), target=tgt.name,
                          omitted=omitted)


def _format_of(realisation: str) -> str:
    """The coefficient format a realisation runs (``"ref32"``: the ``_REF`` arrays)."""
    return realisation.split("-")[0]


def _left_out_head(key: str, fmt: str) -> str:
    """The start of the warning that names a CMSIS array left out (:func:`export_notes` reads it)."""
    return f"{key}_CMSIS_{fmt.upper()} left out: "


def export_notes(exp: FirmwareExport) -> list[str]:
    """The export's warnings as a summary prints them: the CMSIS arrays left out in one line.

    Every warning of ``exp`` but the per-array "left out" ones, in order, then (when an array
    is left out) one line naming each left-out array with its measured error, the bound it
    fails and the target that runs instead. The per-array warnings stay in
    :attr:`FirmwareExport.warnings`, the header's comments and the JSON.

    Parameters
    ----------
    exp : FirmwareExport

    Returns
    -------
    list of str
        The line of the left-out arrays names export's option by field (a
        :class:`~dualdob.errors.Worded`), as the warnings that do.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> p = load_platform()
    >>> exp = build_export(p, p.design("paper"), formats=("f32", "q31"), target="cmsis-f32")
    >>> len([w for w in exp.warnings if "left out" in w]), export_notes(exp)[-1][:66]
    (1, 'CMSIS arrays left out of the header (each marked by a _OMITTED mac')
    """
    heads = {_left_out_head(k, f) for k, fmts in exp.omitted.items() for f in fmts}
    out = [w for w in exp.warnings if not any(w.startswith(h) for h in heads)]
    if not exp.omitted:
        return out
    items, bounds = [], set()
    for ef in exp.filters:
        parts = []
        for fmt in exp.omitted.get(ef.key, ()):
            if fmt in ef.left_out:
                parts.append(f"{fmt} (cannot hold it: {ef.left_out[fmt]})")
                continue
            bad = [c for c in ef.measured.values() if _format_of(c.realisation) == fmt and not c.ok]
            if not bad:
                parts.append(fmt)
                continue
            c = max(bad, key=lambda c: c.error / c.bound)
            bounds.add(c.bound)
            parts.append(f"{fmt} {c.error:.2g}")
        if parts:
            items.append(f"{ef.key} " + ", ".join(parts) + f" (pole radius {ef.worst_radius['f64']:.6f})")
    tgt = TARGETS[exp.target]
    held = all(c.ok for ef in exp.filters for c in ef.measured.values() if c.realisation in tgt.realisations)
    bound = (f"{next(iter(bounds)):g}" if len(bounds) == 1 else "their bound") + " of the output peak"
    out.append(Worded(f"CMSIS arrays left out of the header (each marked by a _OMITTED macro), as their measured error "
                      f"against float64 exceeds {bound}: " + "; ".join(items)
                      + f". The target {tgt.name} runs the {tgt.array} arrays"
                      + (", which pass" if held else " (see the warnings above)")
                      + " ('dualdob export {export.on_inexact}' keeps the others, with their errors)"))
    return out


def judge_realisations(ef: ExportedFilter, *, on_inexact: str = "refuse", target: str = DEFAULT_TARGET
                       ) -> tuple[str, ...]:
    """Refuse or warn about the target's realisations of ``ef``; leave out the other failing arrays.

    The target's realisations (:data:`dualdob.firmware.targets.TARGETS`) and the ``_REF``
    realisation (which the header's DOB steps run) warn above their bound and are refused
    above the refusal bound. Every other CMSIS array (f32 when the target is not
    ``cmsis-f32``, q31, q15) is left out of the header when its measured realisation is above
    its bound, or when the format could not hold the filter at all (``ef.left_out``): code
    that uses such an array then fails to compile instead of running a wrong filter. With
    ``on_inexact="warn"`` (``--allow-inexact``) a measured one is kept, with a warning.

    Parameters
    ----------
    ef : ExportedFilter
        A filter with its ``measured`` realisations.
    on_inexact : {"refuse", "warn"}
        The target above the refusal bound: raise (default), or warn.
    target : str
        The firmware target.

    Returns
    -------
    tuple of str
        The formats whose CMSIS arrays of ``ef`` are left out.

    Warns
    -----
    DualdobWarning
        One per judged realisation above its bound and within the refusal bound; one per
        judged realisation above the refusal bound with ``on_inexact="warn"``; one per array
        left out. :func:`build_export` records them in :attr:`FirmwareExport.warnings`.

    Raises
    ------
    InexactRealisationError
        A judged realisation above its refusal bound with ``on_inexact="refuse"``.
    """
    _check_policy(on_inexact)
    tgt = TARGETS[resolve_target(target)]
    gone: dict[str, None] = {}
    for fmt, why in ef.left_out.items():
        gone[fmt] = None
        warnings.warn(f"{_left_out_head(ef.key, fmt)}{why}; the target {tgt.name} runs "
                      f"{ef.key}{tgt.array}", DualdobWarning, stacklevel=2)
    for c in ef.measured.values():
        fmt = _format_of(c.realisation)
        if c.realisation not in tgt.realisations and c.realisation != "ref32":
            if not c.ok and on_inexact == "warn":   # --allow-inexact: kept, said
                warnings.warn(DualdobWarning.on(None, f"{c.key} ({c.realisation}) differs from float64 by {c.error:.2g} of "
                                                      f"the output peak (above {c.bound:g}; {c.reason}); its CMSIS "
                                                      "array is kept ({export.on_inexact})"), stacklevel=2)
            elif not c.ok and fmt not in gone:
                gone[fmt] = None
                warnings.warn(f"{_left_out_head(ef.key, fmt)}{c.realisation} differs from float64 by "
                              f"{c.error:.2g} of the output peak (above {c.bound:g}; {c.reason}); the target "
                              f"{tgt.name} runs {ef.key}{tgt.array}", DualdobWarning, stacklevel=2)
            continue
        if c.refused:
            line = refusal_line(c, fmt=tgt.name, alternatives=list(ef.measured.values()))
            if on_inexact == "refuse":
                raise InexactRealisationError(line)
            warnings.warn(line, DualdobWarning, stacklevel=2)
        elif not c.ok:
            warnings.warn(f"{c.key} ({c.realisation}) differs from float64 by {c.error:.2g} of the output peak "
                          f"(above {c.bound:g}, below the refusal bound {REFUSE_FACTOR * c.bound:g}; {c.reason})",
                          DualdobWarning, stacklevel=2)
    return tuple(gone)


# ---------------------------------------------------------------------------------------
# C rendering

def _c_double(x: float) -> str:
    s = repr(float(x))
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s


def _c_float(x: float) -> str:
    v = np.float32(x)
    s = np.format_float_scientific(v, unique=True, trim="0") if v != 0 else "0.0"
    if "e" not in s and "." not in s:
        s += ".0"
    return s + "f"


def _c_int(x: int, bits: int) -> str:
    x = int(x)
    if x == -(2 ** bits):
        return f"(-{2 ** bits - 1} - 1)"
    return str(x)


def _rows(items: list[str], per_row: int, indent: str = "    ") -> str:
    lines = [indent + ", ".join(items[i:i + per_row]) for i in range(0, len(items), per_row)]
    return ",\n".join(lines)


def _tf_text(g: Rational | None) -> str:
    if g is None:
        return "(none)"
    fmt = lambda v: "[" + ", ".join(f"{c:.10g}" for c in v) + "]"  # noqa: E731
    return f"num {fmt(g.num)} / den {fmt(g.den)} (descending powers of s)"


def _tuned_dead_time_s(exp: FirmwareExport) -> float:
    """The plant dead time the design was tuned on [s]: the design's record, else the platform's."""
    d = exp.design.Ga_delay_s
    return float(exp.platform.Ga_delay_s if d is None else d)


def _plant_delay_lines(exp: FirmwareExport) -> list[str]:
    """Comment lines naming the plant's dead time, when the design was tuned on one."""
    tau = _tuned_dead_time_s(exp)
    if not tau:
        return []
    return [f"  plant = Ga~ e^(-s {tau:.6g}) (dead time {1e3 * tau:.4g} ms, identified with Ga~): the design was tuned",
            "         on this plant; the dead time is the plant's, no filter below realises it"]


def _design_lines(exp: FirmwareExport) -> list[str]:
    """The header's opening: the design, the rates and the sign convention."""
    p, d, P = exp.platform, exp.design, exp.prefix.upper()
    gam = d.Ga_model if d.Ga_model is not None else p.Ga_model
    gpm = d.Gp_model if d.Gp_model is not None else p.Gp_model
    lines = [
        f"dualdob {__version__}: firmware coefficients of design '{d.name}' on platform '{p.name}'.",
        "Generated file; do not edit. Regenerate with 'dualdob export'.",
        "",
        "Design (continuous time, s in rad/s):",
        f"  Cfa  = {_tf_text(d.Cfa)}",
        f"  Cfp  = {_tf_text(d.Cfp)}",
        f"  Ga~  = {_tf_text(gam)}",
        f"  Gp~  = {_tf_text(gpm)}",
        f"  D~   = {exp.get('CFP_GP').filter.delay_samples} CCD frames (ring buffer, {P}_CFP_GP_DELAY_FRAMES)",
        *_plant_delay_lines(exp),
        "",
        f"Sample rates: fast loops {p.rates.fast_hz:g} Hz (CFA, CFA_GA, CA, CV); "
        f"CCD {p.rates.ccd_hz:g} Hz (CFP, CFP_GP, CP), CCD latency {p.rates.ccd_latency_frames} frames.",
        "",
        "Sign convention:",
    ]
    return lines + ["  " + s.strip() + ("." if not s.strip().endswith(".") else "")
                    for s in SIGN_CONVENTION.split(".  ") if s.strip()]


def _io_lines(exp: FirmwareExport) -> list[str]:
    """Each filter's input and output, with units and rate."""
    lines = [
        "",
        "Filters, inputs -> outputs (SI units, no hidden scaling: the float arrays take and give these",
        "units; a fixed-point filter applies the same H to integer words, so its output word carries",
        "the input's scale factor (a_m = S * word -> Cfa a_m = S * output word); mind the l1 gains below):",
        "  CFA     accelerometer a_m [rad/s^2]    -> V          (fast rate)",
        "  CFA_GA  command u [V]                  -> V          (fast rate; direct feedthrough b0 products)",
        "  CFP     CCD angle th_m [rad]           -> rad/s      (CCD rate)",
        "  CFP_GP  velocity command v [rad/s]     -> rad/s      (CCD rate; strictly proper; + D~ frames)",
    ]
    if any(ef.key in ("CA", "CV", "CP") for ef in exp.filters):
        lines += [
            "  CA      r_a - a_m [rad/s^2]            -> V          (fast rate)",
            "  CV      v - w_m [rad/s]                -> rad/s^2    (fast rate)",
            "  CP      th_ref - th_m [rad]            -> rad/s      (CCD rate)",
        ]
    return lines


def _calling_lines(exp: FirmwareExport) -> list[str]:
    """The calling sequence of the reference code at both rates, and the firmware target."""
    p, P, pl = exp.platform, exp.prefix.upper(), exp.prefix.lower()
    D = exp.get("CFP_GP").filter.delay_samples
    return [
        "",
        "Calling sequence (plain-C reference below; this is the timing 'dualdob verify --discrete' simulates):",
        f"  every CCD frame k ({p.rates.ccd_hz:g} Hz), when the frame's centroid th_m arrives (it already carries",
        f"  the camera latency of {p.rates.ccd_latency_frames} frames; do not delay it again):",
        f"      dp = {pl}_pos_dob_step(&pos, th_m, v_prev);   // v_prev = v of frame k-1 [rad/s], 0 at start",
        "      v  = Cp(th_ref - th_m) - dp;   v_prev = v;      // v [rad/s] held for the fast loop",
        f"    the ring buffer inside pos holds D~ = {D} frame(s) of v ({P}_CFP_GP_DELAY_FRAMES); CFP_GP sees v[k-D~].",
        f"  every fast sample ({p.rates.fast_hz:g} Hz), after reading a_m [rad/s^2] and w_m [rad/s]:",
        "      r_a = Cv(v - w_m);   ca = Ca(r_a - a_m);",
        f"      u = {pl}_acc_dob_step(&acc, ca, a_m);          // solves u = ca - [Cfa a_m - (Cfa Ga~) u] for u [V]",
        "      u = clip(u); write u to the DAC (held until the next sample);",
        f"      {pl}_acc_dob_update(&acc, u);                  // the APPLIED u[k] enters CFA_GA",
        f"  {P}_REAL (default float) is the arithmetic type; -D{P}_REAL=double for a double build.",
        "",
        f"Firmware target: {exp.target} ({TARGETS[exp.target].cores}); it runs the {TARGETS[exp.target].array} "
        "arrays, whose measured",
        "accuracy decided this export. Other CMSIS arrays are written where they pass their check and left out",
        "(a comment and a _OMITTED macro in their place) where they do not"
        + (": " + "; ".join(f"{k} {', '.join(v)}" for k, v in exp.omitted.items()) + "." if exp.omitted else "."),
    ]


def _layout_lines(exp: FirmwareExport) -> list[str]:
    """The layout of each array kind the header holds."""
    pl = exp.prefix.lower()
    lines = [
        "",
        "Layouts (CMSIS-DSP: y = b0 x0 + b1 x1 + b2 x2 + a1' y1 + a2' y2 with a1' = -a1, a2' = -a2):",
        "  _SOS        double, scipy order {b0, b1, b2, a0 = 1, a1, a2} per stage",
        "  _REF        the same sections for the plain-C reference (delta-form state space with",
        f"              residual carry, 9 per stage, state 4/stage: {pl}_sos_ref; float32 within ~1e-6 of exact)",
        "  _CMSIS_F32  {b0, b1, b2, -a1, -a2} per stage: arm_biquad_cascade_df2T_init_f32 (state 2/stage)",
        "              or arm_biquad_cascade_df1_init_f32 (state 4/stage); in float32 these direct forms",
        "              lose accuracy on poles near the unit circle (here pole radius "
        + ", ".join(f"{ef.key} {ef.worst_radius['f64']:.5f}" for ef in sorted(
            exp.filters, key=lambda ef: -ef.worst_radius["f64"])[:2])
        + "): prefer the reference code there",
    ]
    if exp.target == "cmsis-f64":
        lines.append("  _CMSIS_F64  {b0, b1, b2, -a1, -a2} per stage in double: arm_biquad_cascade_df2T_init_f64 "
                     "(state 2/stage; cores with a double-precision FPU)")
    if "q31" in exp.formats:
        lines.append("  _CMSIS_Q31  {b0, b1, b2, -a1, -a2} in Q31 scaled by 2^-_POSTSHIFT_Q31: "
                     "arm_biquad_cascade_df1_init_q31 (state 4/stage); input headroom: one guard bit")
    if "q15" in exp.formats:
        lines.append("  _CMSIS_Q15  {b0, 0, b1, b2, -a1, -a2} in Q15 scaled by 2^-_POSTSHIFT_Q15: "
                     "arm_biquad_cascade_df1_init_q15 (state 4/stage)")
    return lines + ["  (older CMSIS versions take non-const coefficient pointers: cast the const away.)"]


def _filter_check_lines(exp: FirmwareExport) -> list[str]:
    """Per filter and format: pole radius, response error, fixed-point bounds and the measured error."""
    lines = ["",
             "Filters (method; stages; worst pole radius under a 1-LSB change; relative response error "
             "of the rounded coefficients; fixed point: post-shift, arithmetic error bound, l1 gain to the worst stage;",
             f"measured: max|y - y64|/max|y64| of each realisation's kernel against float64 sosfilt on {TEST_SIGNAL}",
             "(fixed point: scaled to half of full scale at the worst stage), bounds in dualdob.firmware.realisability):"]
    for ef in exp.filters:
        lines.append(f"  {ef.key:7s} {ef.filter.fs_hz:g} Hz, {ef.num_stages} stage(s), {ef.filter.method}")
        for fmt in exp.formats:
            if fmt not in ef.formats:
                lines.append(f"    {fmt}: left out ({ef.left_out[fmt]})")
                continue
            q = ef.formats[fmt]
            s = f"    {fmt}: radius {ef.worst_radius[fmt]:.6f}, response error {ef.response_error[fmt]:.2e}"
            if fmt in ("q31", "q15"):
                s += (f", postShift {q.post_shift}, rounding bound {ef.error_bound[fmt]:.2e}, "
                      f"max l1 gain {float(np.max(ef.l1_gains)):.4g}")
            lines.append(s)
        lines.append(f"    _REF in float: response error {ef.response_error['ref32']:.2e}")
        meas = ", ".join(f"{r} {c.error:.2e}{'' if c.ok else ' (ABOVE ' + format(c.bound, 'g') + ')'}"
                         for r, c in ef.measured.items())
        lines.append(f"    measured vs float64: {meas}")
    return lines


def _comment_block(exp: FirmwareExport) -> str:
    """The header's opening comment: what the export holds, how to call it and how each array was checked."""
    lines = _design_lines(exp) + _io_lines(exp) + _calling_lines(exp) + _layout_lines(exp) + _filter_check_lines(exp)
    return "/*\n" + "\n".join((" * " + ln).rstrip() for ln in lines) + "\n */\n"


def _omitted_note(ef: ExportedFilter, F: str, fmt: str, target: str) -> list[str]:
    why = ef.left_out.get(fmt)
    if why is None:
        worst = max((c for r, c in ef.measured.items() if _format_of(r) == fmt), key=lambda c: c.error)
        why = f"{worst.realisation} differs from float64 by {worst.error:.2g} of the output peak ({worst.reason})"
    return [f"/* {F}_CMSIS_{fmt.upper()} left out: {why}; the target {target} runs {F}{TARGETS[target].array} */",
            f"#define {F}_CMSIS_{fmt.upper()}_OMITTED 1"]


def _filter_block(ef: ExportedFilter, P: str, formats: tuple[str, ...], omitted: tuple[str, ...] = (),
                  target: str = DEFAULT_TARGET) -> str:
    n = ef.num_stages
    F = f"{P}_{ef.key}"
    out = [
        f"// ---- {ef.key}: {ef.filter.name} at {ef.filter.fs_hz:g} Hz ({ef.filter.method}) ----",
        f"#define {F}_NUM_STAGES {n}",
        f"#define {F}_FS_HZ {_c_double(ef.filter.fs_hz)}",
        f"#define {F}_STATE_DF1 {4 * n}   // state words for the DF1 kernels (f32, q31, q15)",
        f"#define {F}_STATE_DF2T {2 * n}  // state words for arm_biquad_cascade_df2T_f32",
        f"#define {F}_STATE_REF {REF_STATE_PER_STAGE * n}   // state words for {P.lower()}_sos_ref",
    ]
    if ef.key == "CFP_GP":
        out.append(f"#define {F}_DELAY_FRAMES {ef.filter.delay_samples}  /* model delay D~ after the sections [frames] */")
    sos = ef.formats["f64"].filter.sos
    out.append(f"static const double {F}_SOS[{6 * n}] = {{\n" + _rows([_c_double(v) for v in sos.ravel()], 6) + "\n};")
    ref = reference_coefficients(sos)
    out.append(f"/* {P.lower()}_sos_ref realisation of the same sections: {{d, c1, c2, g1, g2, f11, f12, f21, f22}} per stage */")
    out.append(f"static const {P}_REAL {F}_REF[{REF_COEFS_PER_STAGE * n}] = {{\n"
               + _rows([f"{P}_R({_c_double(v)})" for v in ref.ravel()], 3) + "\n};")
    omit_f32 = "f32" in omitted
    if target == "cmsis-f64":
        out.append(f"static const double {F}_CMSIS_F64[{5 * n}] = {{\n"
                   + _rows([_c_double(v) for v in ef.formats["f64"].cmsis], 5) + "\n};")
    if omit_f32:
        out += _omitted_note(ef, F, "f32", target)
    else:
        out.append(f"static const float {F}_CMSIS_F32[{5 * n}] = {{\n"
                   + _rows([_c_float(v) for v in ef.formats["f32"].cmsis], 5) + "\n};")
    if ef.key == "CFP_GP" and ef.filter.delay_samples == 0:
        out.append("/* z * CFP_GP (one frame earlier, proper): fed v[k-1] when the model delay is 0 frames */")
        if not omit_f32:
            adv = advanced_sections(ef.formats["f32"].cmsis)
            out.append(f"static const float {F}_ADV_CMSIS_F32[{5 * n}] = {{\n" + _rows([_c_float(v) for v in adv], 5)
                       + "\n};")
        aref = reference_coefficients(advanced_sos(sos))
        out.append(f"static const {P}_REAL {F}_ADV_REF[{REF_COEFS_PER_STAGE * n}] = {{\n"
                   + _rows([f"{P}_R({_c_double(v)})" for v in aref.ravel()], 3) + "\n};")
    for fmt in ("q31", "q15"):
        if fmt in formats and fmt in omitted:
            out += _omitted_note(ef, F, fmt, target)
    if "q31" in formats and "q31" not in omitted:
        q = ef.formats["q31"]
        out.append(f"#define {F}_POSTSHIFT_Q31 {q.post_shift}")
        out.append(f"static const int32_t {F}_CMSIS_Q31[{5 * n}] = {{\n" + _rows([_c_int(v, 31) for v in q.cmsis], 5) + "\n};")
    if "q15" in formats and "q15" not in omitted:
        q = ef.formats["q15"]
        c = np.asarray(q.cmsis).reshape(-1, 5)
        c15 = np.column_stack([c[:, 0], np.zeros(len(c), dtype=np.int64), c[:, 1:]]).ravel()
        out.append(f"#define {F}_POSTSHIFT_Q15 {q.post_shift}")
        out.append(f"static const int16_t {F}_CMSIS_Q15[{6 * n}] = {{\n" + _rows([_c_int(v, 15) for v in c15], 6) + "\n};")
    return "\n".join(out) + "\n"


def advanced_sos(sos: np.ndarray) -> np.ndarray:
    """``z H`` of strictly proper sections in scipy layout (see :func:`advanced_sections`)."""
    s = np.asarray(sos, dtype=float)
    c = advanced_sections(np.column_stack([s[:, :3], -s[:, 4:]]).ravel()).reshape(-1, 5)
    return np.column_stack([c[:, :3], np.ones(len(c)), -c[:, 3:]])


def advanced_sections(cmsis: np.ndarray) -> np.ndarray:
    """``z H`` of a strictly proper cascade in CMSIS layout: un-delay the first numerator with b0 = 0.

    Raises
    ------
    DualdobInputError
        If no section has ``b0 = 0`` (the cascade has a direct feedthrough).
    """
    c = np.array(cmsis, dtype=float).reshape(-1, 5)
    for k in range(len(c)):
        if c[k, 0] == 0.0 and np.any(c[k, :3] != 0.0):
            c[k, :3] = [c[k, 1], c[k, 2], 0.0]
            return c.ravel()
    raise DualdobInputError("CfpGp has a direct feedthrough; it must be strictly proper (a zero-order-hold model)")


def export_header(platform: Platform, design: Design, *, formats: Sequence[str] | str = ("f32", "q31"),
                  prefix: str = "DUALDOB", include_controllers: bool = False,
                  discrete: DiscreteDesign | None = None, on_inexact: str = "refuse",
                  target: str = DEFAULT_TARGET) -> FirmwareExport:
    """Render the C header of ``design`` on ``platform``.

    Parameters
    ----------
    platform : Platform
    design : Design
    formats : sequence of str or str
        Among ``f64, f32, q31, q15`` (``"f32,q31"`` accepted); f64 and f32 are always written.
    prefix : str
        Macro prefix (upper-cased); functions and types use it lower-cased.
    include_controllers : bool
        Also export ``CA``, ``CV``, ``CP``.
    discrete : DiscreteDesign, optional
        Pre-computed discretisation (default :func:`discretize_design`).
    on_inexact : {"refuse", "warn"}
        What to do when a realisation is above its refusal bound (:func:`build_export`).
    target : str
        The firmware target (:mod:`dualdob.firmware.targets`, default ``delta-f32``).

    Returns
    -------
    FirmwareExport
        With ``header_text`` set.

    Raises
    ------
    UnsupportedFormatError, CoefficientOverflowError, SectionStabilityError, PrefixError,
    InexactRealisationError
    """
    exp = build_export(platform, design, formats=formats, include_controllers=include_controllers,
                       prefix=prefix, discrete=discrete, on_inexact=on_inexact, target=target)
    P = prefix.upper()
    guard = f"{P}_COEFFS_H"
    parts = [
        _comment_block(exp),
        f"#ifndef {guard}\n#define {guard}\n",
        "#include <stdint.h>\n#include <string.h>\n",
        "#ifdef __cplusplus\nextern \"C\" {\n#endif\n",
        f"#define {P}_TOOL_VERSION \"dualdob {__version__}\"",
        f"#define {P}_FAST_HZ {_c_double(platform.rates.fast_hz)}",
        f"#define {P}_CCD_HZ {_c_double(platform.rates.ccd_hz)}\n",
        f"/* arithmetic type of the C reference ({prefix.lower()}_sos_ref, the DOB steps): float as on a Cortex-M4F;\n"
        f" * define {P}_REAL to double before including this header for a double-precision build. */\n"
        f"#ifndef {P}_REAL\n#define {P}_REAL float\n#endif\n"
        f"#define {P}_R(x) (({P}_REAL)(x))  /* _REF literals: rounded once, at compile time */\n",
    ]
    parts += [_filter_block(ef, P, exp.formats, exp.omitted.get(ef.key, ()), exp.target) for ef in exp.filters]
    parts.append(render_reference(prefix))
    parts.append("#ifdef __cplusplus\n}\n#endif\n")
    parts.append(f"#endif /* {guard} */\n")
    text = "\n".join(parts)
    return FirmwareExport(exp.platform, exp.design, exp.discrete, exp.filters, exp.formats, exp.prefix, text,
                          exp.warnings, exp.target, exp.omitted)


def _tf_json(g: Rational | None) -> dict[str, Any] | None:
    return None if g is None else {"num": [float(v) for v in g.num], "den": [float(v) for v in g.den]}


def export_json(platform: Platform, design: Design, *, formats: Sequence[str] | str = ("f32", "q31"),
                include_controllers: bool = False, discrete: DiscreteDesign | None = None,
                on_inexact: str = "refuse", target: str = DEFAULT_TARGET) -> dict[str, Any]:
    """The same sections as :func:`export_header`, as a JSON-ready dict (schema ``dualdob.firmware`` v1).

    Layout: ``{"schema", "version", "tool_version", "design": {name, Cfa, Cfp, Ga_model,
    Gp_model, plant_dead_time_s}, "rates": {fast_hz, ccd_hz, ccd_latency_frames}, "sign_convention",
    "filters": {KEY: {"name", "fs_hz", "method", "num_stages", "delay_samples", "state_df1",
    "state_df2t", "l1_gains", "sos" (f64, scipy order, rows), "reference" {"layout",
    "state_per_stage", "coefs"} (the C reference's realisation), "formats": {fmt: {"cmsis"
    (the CMSIS array: f32 values or integers), "post_shift", "coef_lsb", "worst_pole_radius",
    "response_error", "rounding_bound"}}, "measured": {realisation: {"filter", "realisation",
    "error", "bound", "refuse_above", "ok", "refused", "reason"}}}}, "test_signal", "warnings"}``.
    q15 ``cmsis`` is in the 6-per-stage layout.
    """
    exp = build_export(platform, design, formats=formats, include_controllers=include_controllers,
                       discrete=discrete, on_inexact=on_inexact, target=target)
    return export_to_json(exp)


def export_to_json(exp: FirmwareExport) -> dict[str, Any]:
    """The JSON document (layout: :func:`export_json`) of an already built export."""
    platform, d = exp.platform, exp.design
    filters: dict[str, Any] = {}
    for ef in exp.filters:
        fm: dict[str, Any] = {}
        for fmt in exp.formats:
            if fmt in exp.omitted.get(ef.key, ()):
                why = ef.left_out.get(fmt) or "; ".join(
                    f"{c.realisation} {c.error:.2g} of the output peak (above {c.bound:g})"
                    for r, c in ef.measured.items() if _format_of(r) == fmt and not c.ok)
                fm[fmt] = {"cmsis": None, "omitted": f"fails its check: {why}; the target {exp.target} runs "
                                                     f"{ef.key}{TARGETS[exp.target].array}"}
                continue
            q = ef.formats[fmt]
            if fmt == "q15":
                c = np.asarray(q.cmsis).reshape(-1, 5)
                arr: list[Any] = [int(v) for v in np.column_stack([c[:, 0], np.zeros(len(c), dtype=np.int64), c[:, 1:]]).ravel()]
            elif fmt == "q31":
                arr = [int(v) for v in q.cmsis]
            else:
                arr = [float(v) for v in q.cmsis]
            fm[fmt] = {"cmsis": arr, "post_shift": q.post_shift, "coef_lsb": q.coef_lsb,
                       "worst_pole_radius": ef.worst_radius[fmt], "response_error": ef.response_error[fmt],
                       "rounding_bound": ef.error_bound[fmt]}
        filters[ef.key] = {
            "name": ef.filter.name, "fs_hz": ef.filter.fs_hz, "method": ef.filter.method,
            "num_stages": ef.num_stages, "delay_samples": int(ef.filter.delay_samples),
            "state_df1": 4 * ef.num_stages, "state_df2t": 2 * ef.num_stages,
            "l1_gains": [float(v) for v in ef.l1_gains],
            "sos": [[float(v) for v in row] for row in ef.formats["f64"].filter.sos],
            "reference": {"layout": "d c1 c2 g1 g2 f11 f12 f21 f22 per stage (delta-form state space, "
                                    "dualdob.firmware.realization)", "state_per_stage": REF_STATE_PER_STAGE,
                          "coefs": [float(v) for v in reference_coefficients(ef.filter.sos).ravel()]},
            "formats": fm,
            "measured": {r: c.to_dict() for r, c in ef.measured.items()},
        }
    return {
        "schema": FIRMWARE_SCHEMA, "version": FIRMWARE_VERSION, "tool_version": __version__,
        "design": {"name": d.name, "Cfa": _tf_json(d.Cfa), "Cfp": _tf_json(d.Cfp),
                   "Ga_model": _tf_json(d.Ga_model if d.Ga_model is not None else platform.Ga_model),
                   "Gp_model": _tf_json(d.Gp_model if d.Gp_model is not None else platform.Gp_model),
                   "plant_dead_time_s": _tuned_dead_time_s(exp)},
        "platform": platform.name,
        "rates": {"fast_hz": platform.rates.fast_hz, "ccd_hz": platform.rates.ccd_hz,
                  "ccd_latency_frames": platform.rates.ccd_latency_frames},
        "sign_convention": SIGN_CONVENTION,
        "formats": list(exp.formats), "target": exp.target,
        "omitted_cmsis_f32": [k for k, v in exp.omitted.items() if "f32" in v],
        "omitted": {k: list(v) for k, v in exp.omitted.items()},
        "test_signal": TEST_SIGNAL,
        "warnings": list(exp.warnings),
        "filters": filters,
    }
