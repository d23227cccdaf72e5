"""The options of ``dualdob identify`` as typed records, parsed and checked once.

:func:`parse_options` turns click's keyword arguments into an :class:`IdentifyOptions`: where the
results go, how the inputs are read (:class:`~dualdob.sysid.sources.InputOptions`), what the
fit may do (:class:`FitOptions`), what the output sensor measures
(:class:`~dualdob.sysid.quantity.OutputQuantity`) and the MIMO channel (:class:`MimoOptions`).
Every inconsistency among options is a :class:`~dualdob.errors.SpecificationError` naming them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dualdob.errors import SpecificationError
from dualdob.plotting import check_image_path
from dualdob.sysid.errors import IdentificationError
from dualdob.sysid.matfile import parse_var_options
from dualdob.sysid.quantity import EXPERIMENT_QUANTITY, OutputQuantity, output_quantity
from dualdob.sysid.sources import InputOptions

from .quantities import parse_band, parse_quantity

__all__ = ["Destinations", "FitOptions", "MimoOptions", "IdentifyOptions", "parse_options", "parse_columns"]


@dataclass(frozen=True)
class Destinations:
    """Where the results go: model.json, the optional plot, JSON or text on stdout."""

    output: str
    plot_path: str | None
    as_json: bool


@dataclass(frozen=True)
class FitOptions:
    """What the fits of ``Ga~`` and ``Gp~`` may do (keyword arguments of :func:`dualdob.sysid.identify`)."""

    band_ga_hz: tuple[float, float] | None = None
    band_gp_hz: tuple[float, float] | None = None
    fix_ta_s: float | None = None
    fit_gain: bool = False
    fit_delay: bool = False
    coherence_min: float = 0.5
    sampling: str = "auto"
    crosscheck_tol: float = 0.10
    gp_form: str = "lag2"
    force: bool = False
    period_samples: int | None = None

    def identify_kwargs(self, platform: Any) -> dict[str, Any]:
        """The keyword arguments of :func:`dualdob.sysid.identify` (with ``platform``)."""
        return dict(platform=platform, band_ga_hz=self.band_ga_hz, band_gp_hz=self.band_gp_hz, fit_gain=self.fit_gain,
                    fit_delay=self.fit_delay, fix_ta_s=self.fix_ta_s, sampling=self.sampling,
                    crosscheck_tol=self.crosscheck_tol, gp_form=self.gp_form, force=self.force,
                    coherence_min=self.coherence_min, period_samples=self.period_samples)


@dataclass(frozen=True)
class MimoOptions:
    """``--mimo``: the channels of each experiment and the one identified (0-based positions)."""

    input_cols: tuple[int | str, ...]
    output_cols: tuple[int | str, ...]
    channel: tuple[int, int]


@dataclass(frozen=True)
class IdentifyOptions:
    """Everything ``dualdob identify`` was asked."""

    input_paths: tuple[str, ...]
    dest: Destinations
    read: InputOptions
    steps: list[str | None]
    fit: FitOptions
    platform_path: str | None = None
    output: OutputQuantity | None = None
    mimo: MimoOptions | None = None
    list_only: bool = False
    merge: bool = False
    validate_path: str | None = None
    validate_steps: str | None = None
    lines_from: str | None = None


def _col(c: str) -> int | str:
    return int(c) if c.lstrip("-").isdigit() else c


def parse_columns(text: str, option: str) -> tuple[int | str, ...]:
    """``"0,1,2"`` or ``"u1,u2"`` -> column indices or names.

    Examples
    --------
    >>> parse_columns("0, 2", "--input-col"), parse_columns("u1,u2", "--input-col")
    ((0, 2), ('u1', 'u2'))
    """
    parts = [p.strip() for p in str(text).split(",")]
    if not all(parts):
        raise SpecificationError(f"{option}: {text!r} has an empty column; give comma-separated indices or names")
    return tuple(_col(p) for p in parts)


def _channel(text: str | None) -> tuple[int, int]:
    if text is None:
        raise SpecificationError("--mimo needs --channel OUT,IN: the output and input (0-based, in the order of "
                                 "--output-col and --input-col) of the channel to identify, e.g. --channel 0,0")
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise SpecificationError(f"--channel: {text!r} is not OUT,IN (two 0-based indices, e.g. 1,1)")
    return int(parts[0]), int(parts[1])


def _fit_options(kw: dict[str, Any]) -> FitOptions:
    coherence_min, crosscheck_tol, period = kw["coherence_min"], kw["crosscheck_tol"], kw["period_samples"]
    if not (0 <= coherence_min < 1):
        raise SpecificationError(f"--coherence-min: {coherence_min!r} must lie in [0, 1)")
    if not (crosscheck_tol > 0):
        raise SpecificationError(f"--crosscheck-tol: {crosscheck_tol!r} must be positive")
    if period is not None and period < 4:
        raise SpecificationError(f"--period: {period} samples is too short (at least 4)")
    return FitOptions(
        band_ga_hz=None if kw["band_ga"] is None else parse_band(kw["band_ga"], "--band-ga"),
        band_gp_hz=None if kw["band_gp"] is None else parse_band(kw["band_gp"], "--band-gp"),
        fix_ta_s=None if kw["fix_ta"] is None else parse_quantity(kw["fix_ta"], "time", "--fix-ta", allow_zero=True),
        fit_gain=kw["fit_gain"], fit_delay=kw["fit_delay"], coherence_min=coherence_min, sampling=kw["sampling"],
        crosscheck_tol=crosscheck_tol, gp_form=kw["gp_form"], force=kw["force"], period_samples=period)


def _output_quantity(kw: dict[str, Any]) -> OutputQuantity | None:
    q, unit, sens = kw["output_quantity"], kw["output_unit"], kw["output_sensitivity"]
    if q is None and unit is None and sens is None:
        return None
    try:
        return output_quantity(q, unit, sens, default=EXPERIMENT_QUANTITY[kw["experiment"]])
    except IdentificationError as exc:
        raise SpecificationError.on(None, exc.template) from None      # keeps its fields for the flags


def parse_options(input_paths: tuple[str, ...], kw: dict[str, Any]) -> IdentifyOptions:
    """Check the options of ``dualdob identify`` together and group them (module docstring).

    Raises
    ------
    SpecificationError
        Options that contradict each other or a value out of its range.
    """
    mimo = kw["mimo"]
    if len(input_paths) > 1 and not (kw["merge"] or mimo):
        raise SpecificationError(f"{len(input_paths)} inputs given; pass --merge to fit one model to all of them, "
                                 "or give one file")
    if mimo and kw["merge"]:
        raise SpecificationError("--mimo and --merge: the INPUTs of --mimo are the experiments of one MIMO system; "
                                 "drop --merge")
    if kw["plot_path"]:
        check_image_path(kw["plot_path"])
    fit = _fit_options(kw)
    fs = None if kw["fs_hz"] is None else parse_quantity(kw["fs_hz"], "frequency", "--fs")
    if kw["is_frf"] and fit.sampling == "zoh" and fs is None:
        raise SpecificationError("--sampling zoh with --frf needs --fs (the sample rate the FRF was measured at, Hz)")
    steps_paths = kw["steps_paths"]
    if len(steps_paths) not in (0, 1, len(input_paths)):
        raise SpecificationError(f"--steps given {len(steps_paths)} times for {len(input_paths)} inputs; give it once "
                                 "for all of them or once per input, in order")
    steps = list(steps_paths) * len(input_paths) if len(steps_paths) == 1 else list(steps_paths) or [None] * len(input_paths)
    oq = _output_quantity(kw)
    if oq is not None and oq.quantity != EXPERIMENT_QUANTITY[kw["experiment"]] and (kw["merge"] or kw["validate_path"]):
        raise SpecificationError(f"--output-quantity {oq.quantity} with {'--merge' if kw['merge'] else '--validate'}: "
                                 "not supported; identify each record alone")
    ref = kw["reference_col"]
    mopt = None
    if mimo:
        if ref is not None:
            raise SpecificationError("--reference-col with --mimo: the MIMO estimate is open loop; drop one")
        mopt = MimoOptions(parse_columns(kw["input_col"], "--input-col"), parse_columns(kw["output_col"], "--output-col"),
                           _channel(kw["channel"]))
    elif kw["channel"] is not None:
        raise SpecificationError("--channel picks a channel of a MIMO estimate; it needs --mimo")
    read = InputOptions(experiment=kw["experiment"], is_frf=kw["is_frf"], fs_hz=fs, input_col=_col(kw["input_col"]),
                        output_col=_col(kw["output_col"]), excitation=kw["excitation"], steps=steps[0],
                        record=kw["record"], rsp=kw["rsp"], ref=kw["ref"], var=parse_var_options(kw["var_items"]),
                        averages=kw["averages"], reference_col=None if ref is None else _col(ref))
    return IdentifyOptions(input_paths=input_paths, dest=Destinations(kw["output"], kw["plot_path"], kw["as_json"]),
                           read=read, steps=steps, fit=fit, platform_path=kw["platform_path"], output=oq, mimo=mopt,
                           list_only=kw["list_only"], merge=kw["merge"], validate_path=kw["validate_path"],
                           validate_steps=kw["validate_steps"], lines_from=kw["lines_from"])
