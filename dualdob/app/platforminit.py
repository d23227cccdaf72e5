"""A platform file from what the rig's engineer has (``dualdob platform init``).

Inputs, as a :class:`InitRequest`: the plant (``Ga~`` and, where identified, ``Gp~`` from a
``model.json``, or transfer functions), the loop and CCD rates and latency, and either the rig's
own controllers Ca, Cv, Cp or stated crossovers to design them for
(:func:`dualdob.loops.loopdesign.design_loops`). Sensor noise the engineer does not give is
the reference platform's, marked DEFAULT in the file.

The plant in the written file is the model (``plant.Ga = model.Ga = Ga~``): the tools know
nothing better about the rig than its identified model. Without an identified ``Gp~``, the file's
``Gp~`` is derived from ``Ga~`` and the controllers, ``Gp~ = (1/s) w/v`` with the velocity object
``w/v`` of :func:`dualdob.velocity.velocity_object`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping

from dualdob.errors import PlatformFileError, SpecificationError
from dualdob.loops.loopdesign import (
    LoopDesign,
    LoopSummary,
    check_crossovers,
    default_crossovers_hz,
    design_loops,
    loop_summary,
)
from dualdob.lti import Rational
from dualdob.platform import Actuator, Platform, Rates, check_block, check_rates, load_platform
from dualdob.platformtoml import NOISE_UNITS, PlatformNotes, format_rational, platform_toml
from dualdob.velocity import derived_gp

__all__ = ["InitRequest", "InitResult", "build_platform"]


@dataclass(frozen=True)
class InitRequest:
    """What ``platform init`` is given.

    Attributes
    ----------
    name : str
        Platform name (``[platform] name``).
    fast_hz, ccd_hz : float
        Fast loop and CCD rates [Hz].
    ccd_latency_frames : int
        CCD latency [frames].
    Ga, Gp : Rational or None
        ``Ga~`` [rad/s^2 per V] and ``Gp~`` [rad per rad/s]; ``Gp`` ``None``: derived.
    plant_source : str
        Where ``Ga``/``Gp`` come from (for the file's comments), e.g. ``"model.json"``.
    Gp_delay_s : float
        Fitted dead time of ``Gp~`` [s] (model file); added to the observer delay in whole frames.
    Ga_delay_s : float
        Fitted dead time of ``Ga~`` [s] (model file): the plant's (``[plant] Ga_delay_s``).
    controllers : dict of str to Rational
        ``Ca``, ``Cv``, ``Cp`` given by the user (all three, or none with ``design``).
    controller_text : dict of str to str
        The expressions they were given as (comments).
    design : bool
        Design the controllers (``--design-loops``).
    crossovers_hz : dict of str to float
        Stated crossovers of the loops to design (missing ones: the defaults from the rates).
    noise : dict of str to float
        :class:`~dualdob.platform.SensorNoise` fields given; the others are defaults.
    description : str
    """

    name: str
    fast_hz: float
    ccd_hz: float
    ccd_latency_frames: int
    Ga: Rational | None
    Gp: Rational | None = None
    plant_source: str = ""
    Gp_delay_s: float = 0.0
    Ga_delay_s: float = 0.0
    controllers: Mapping[str, Rational] = field(default_factory=dict)
    controller_text: Mapping[str, str] = field(default_factory=dict)
    design: bool = False
    crossovers_hz: Mapping[str, float] = field(default_factory=dict)
    noise: Mapping[str, float] = field(default_factory=dict)
    description: str = ""


@dataclass(frozen=True)
class InitResult:
    """The platform, its file's text, and what its loops achieve.

    Attributes
    ----------
    platform : Platform
    text : str
        The TOML file.
    summary : LoopSummary
        Crossovers, disk margins and multi-rate stability of the three loops.
    design : LoopDesign or None
        With ``--design-loops``.
    notes : list of str
        What the file took as default or derived (printed by the command).
    """

    platform: Platform
    text: str
    summary: LoopSummary
    design: LoopDesign | None
    notes: list[str]


def _checked_rates(req: InitRequest) -> Rates:
    """The request's rates and latency, checked (whole ratio, positive, latency >= 0)."""
    for name, v in (("fast_hz", req.fast_hz), ("ccd_hz", req.ccd_hz)):
        if not (math.isfinite(v) and v > 0):
            raise SpecificationError.on(name, f"{v!r} must be a positive rate in Hz")
    if req.ccd_latency_frames < 0:
        raise SpecificationError.on("ccd_latency_frames", f"{req.ccd_latency_frames} must be a whole number >= 0")
    try:   # check_rates names the rates as given: here the request's fields, as a template
        return check_rates(req.fast_hz, req.ccd_hz, int(req.ccd_latency_frames), "{fast_hz} / {ccd_hz}")
    except PlatformFileError as exc:
        raise SpecificationError.on(None, f"{exc}; choose rates whose ratio is a whole number (e.g. 2000 and 50)") from None


def _checked_blocks(req: InitRequest, src: str) -> dict[str, Rational]:
    """The plant, the models and the given controllers checked; the given controllers by name."""
    if req.Ga is None:
        raise SpecificationError.on(None, "platform init needs the plant: {model_path} model.json (an identified Ga~) or "
                                    "{Ga} EXPR")
    if req.Ga.is_zero or not req.Ga.is_proper:
        raise SpecificationError(f"{src}: Ga~ must be proper and non-zero")
    check_block(req.Ga, f"{src}: Ga~")
    if req.Gp is not None:
        check_block(req.Gp, f"{src}: Gp~", allow_origin=True)
    given = {k: v for k, v in req.controllers.items() if v is not None}
    if req.design and given:
        raise SpecificationError.on(None, f"{{design}} designs Ca, Cv and Cp; do not also give "
                                    f"{', '.join('{' + k + '}' for k in given)}")
    if not req.design and set(given) != {"Ca", "Cv", "Cp"}:
        missing = ["{" + k + "}" for k in ("Ca", "Cv", "Cp") if k not in given]
        raise SpecificationError.on(None, f"missing {', '.join(missing)}: give the rig's three controllers ({{Ca}}, "
                                    "{Cv}, {Cp}) or {design} to design them")
    for k, g in given.items():
        _check_controller(k, g)
    unknown = set(req.noise) - set(NOISE_UNITS)
    if unknown:
        raise SpecificationError(f"unknown noise entries {sorted(unknown)}")
    return given


def _check_controller(k: str, g: Rational) -> None:
    """Refuse a given controller ``k`` (``"Ca"``, ``"Cv"``, ``"Cp"``) that is unstable or zero, naming its field."""
    try:   # check_block names the block as given: here the request's field, as a template
        check_block(g, "{" + k + "}", allow_origin=(k != "Ca"))
    except PlatformFileError as exc:
        raise PlatformFileError.on(None, str(exc)) from None
    if g.is_zero:
        raise SpecificationError.on(k, "the controller is identically zero")


def _first_platform(req: InitRequest, rates: Rates, given: Mapping[str, Rational], src: str,
                    notes: list[str]) -> Platform:
    """The platform of the request before its loops are designed (the reference's controllers stand in)."""
    ref = load_platform()
    noise = replace(ref.noise, **dict(req.noise)) if req.noise else ref.noise
    lat = int(req.ccd_latency_frames)
    extra = req.Gp_delay_s * req.ccd_hz
    model_delay = lat + int(round(extra))
    if extra > 0:
        notes.append(f"Gp~ dead time {1e3 * req.Gp_delay_s:.3g} ms from {src}: the position observer's delay is "
                     f"{model_delay} frames (latency {lat} + {int(round(extra))})")
    return Platform(
        name=req.name, Ga=req.Ga, Ga_model=req.Ga, Gp_model=req.Gp if req.Gp is not None else Rational([1.0], [1.0, 0.0]),
        model_delay_frames=model_delay, Ca=given.get("Ca", ref.Ca), Cv=given.get("Cv", ref.Cv),
        Cp=given.get("Cp", ref.Cp), rates=rates, noise=noise, actuator=Actuator(), designs={}, source=req.name,
        Ga_delay_s=float(req.Ga_delay_s),
    )


def _designed(base: Platform, req: InitRequest, gm_db: float, pm_deg: float,
              block_notes: dict[str, str]) -> tuple[Platform, LoopDesign]:
    """``base`` with the three loops designed for the request's crossovers (``--design-loops``), and the design.

    Raises
    ------
    SpecificationError
        The design misses the margins at a break point.
    """
    rates = base.rates
    targets = {**default_crossovers_hz(rates.fast_hz, rates.ccd_hz), **dict(req.crossovers_hz)}
    check_crossovers(targets, rates.fast_hz, rates.ccd_hz, base.delay_s)
    design = design_loops(base, targets, gm_db=gm_db, pm_deg=pm_deg)
    base = base.with_changes(Ca=design.Ca, Cv=design.Cv, Cp=design.Cp)
    if not design.summary.meets(gm_db, pm_deg):
        s = design.summary
        worst = min(s.margins.points.values(), key=lambda m: m.alpha)
        raise SpecificationError.on(
            "design", f"no controller of the searched shapes reaches {gm_db:g} dB / {pm_deg:g} deg at every break "
            f"point with crossovers {targets['acceleration']:g} / {targets['velocity']:g} / {targets['position']:g} Hz "
            f"(best: {worst.gain_margin_db:.2f} dB / {worst.phase_margin_deg:.1f} deg at {worst.point}"
            f"{'' if s.stable else ', unstable in the multi-rate loop'}); lower {{crossover_a}}/-v/-p")
    for k, loop in (("Ca", "acceleration"), ("Cv", "velocity"), ("Cp", "position")):
        block_notes[f"controllers.{k}"] = (f"designed for a {targets[loop]:g} Hz {loop} crossover "
                                           f"(platform init --design-loops): {format_rational(getattr(base, k), 5)}")
    return base, design


def _with_models(base: Platform, req: InitRequest, src: str, block_notes: dict[str, str], notes: list[str]) -> Platform:
    """``base`` with its ``Gp~`` (given, or derived from ``Ga~`` and the controllers), the models' notes written."""
    if req.Gp is None:
        base = base.with_changes(Gp_model=derived_gp(req.Ga, base.Ca, base.Cv, req.Ga_delay_s))
        block_notes["model.Gp"] = "Gp~ = (1/s) w/v, derived from Ga~ and Ca, Cv (no identified Gp~), v [rad/s] -> angle [rad]"
        notes.append("Gp~ derived from Ga~ and the controllers Ca, Cv (no identified Gp~ given)")
    else:
        block_notes["model.Gp"] = f"Gp~ from {src}, v [rad/s] -> angle [rad]"
    block_notes["plant.Ga"] = f"true plant = the model Ga~ from {src} (the best knowledge of the rig), u [V] -> a [rad/s^2]"
    if req.Ga_delay_s:
        notes.append(f"Ga~ dead time {1e3 * req.Ga_delay_s:.3g} ms from {src}: the plant's ([plant] Ga_delay_s)")
    block_notes["model.Ga"] = f"Ga~ from {src}, u [V] -> a [rad/s^2]"
    return base


def _file_header(req: InitRequest, base: Platform, summary: LoopSummary, design: LoopDesign | None, src: str) -> tuple[str, ...]:
    """The comment lines at the top of the platform file: where it comes from and its loops' margins."""
    rates = base.rates
    dm = summary.margins
    margins = " / ".join(f"{dm[p].gain_margin_db:.1f} dB {dm[p].phase_margin_deg:.0f} deg" for p in ("u", "r_a", "v"))
    if design is not None:
        t = design.targets_hz
        how = (f"Controllers: designed by --design-loops for crossovers {t['acceleration']:g} / {t['velocity']:g} / "
               f"{t['position']:g} Hz (acceleration / velocity / position).")
    else:
        how = "Controllers: the rig's own (--ca, --cv, --cp)."
    return (f"dualdob platform '{req.name}', written by 'dualdob platform init'.",
            f"Plant from {src}; rates {rates.fast_hz:g} Hz / {rates.ccd_hz:g} Hz, CCD latency "
            f"{int(req.ccd_latency_frames)} frame(s).", how,
            f"Three loops: balanced disk margins {margins} at u / r_a / v; multi-rate spectral radius "
            f"{summary.spectral_radius:.6g} per CCD frame.")


def build_platform(req: InitRequest, *, gm_db: float = 6.0, pm_deg: float = 30.0) -> InitResult:
    """Assemble, check and render the platform of ``req``.

    Raises
    ------
    SpecificationError, PlatformFileError
        An item that cannot make a platform (named, with the fix): no plant, an improper or
        unstable block, rates that are not whole multiples, a latency or crossovers the loops
        cannot reach, a loop design that misses the margins, given controllers whose three loops
        are unstable in the multi-rate loop.

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> ref = load_platform()
    >>> r = build_platform(InitRequest("copy", 5000.0, 100.0, 2, ref.Ga_model, ref.Gp_model,
    ...                    controllers={"Ca": ref.Ca, "Cv": ref.Cv, "Cp": ref.Cp}))
    >>> r.summary.stable, r.platform.rates.ratio
    (True, 50)
    """
    rates = _checked_rates(req)
    src = req.plant_source or "the plant"
    given = _checked_blocks(req, src)
    notes: list[str] = []
    base = _first_platform(req, rates, given, src, notes)
    block_notes: dict[str, str] = {}
    design = None
    if req.design:
        base, design = _designed(base, req, gm_db, pm_deg, block_notes)
    else:
        for k in ("Ca", "Cv", "Cp"):
            block_notes[f"controllers.{k}"] = f"given: {req.controller_text.get(k) or format_rational(given[k], 6)}"
    base = _with_models(base, req, src, block_notes, notes)
    defaults = frozenset(f for f in NOISE_UNITS if f not in req.noise)
    if defaults:
        notes.append(f"sensor noise: {len(defaults)} of {len(NOISE_UNITS)} entries are the reference platform's defaults "
                     "(marked DEFAULT in the file; replace them with the sensors' datasheet figures)")
    summary = loop_summary(base) if design is None else design.summary
    if not summary.stable:
        raise SpecificationError.on(
            None, f"the three loops with the given controllers are unstable in the multi-rate loop (spectral radius "
            f"{summary.spectral_radius:.4g} per CCD frame): check {{Ca}}, {{Cv}}, {{Cp}} against the plant, or use "
            "{design}")
    header = _file_header(req, base, summary, design, src)
    text = platform_toml(base, PlatformNotes(header=header, blocks=block_notes, noise_defaults=defaults,
                                             description=req.description or f"platform '{req.name}' from {src}"))
    return InitResult(base, text, summary, design, notes)

