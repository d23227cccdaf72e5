"""``dualdob tune``: place the notch and lead-lag of the dual DOB by constrained optimisation.

The option defaults are :class:`dualdob.tuning.TuneSpec`'s (read from its fields, not repeated),
and the command calls :func:`dualdob.app.api.tune`; this module parses, prints and plots.
"""

from __future__ import annotations

import logging
import math
from dataclasses import fields as fields_of
from pathlib import Path
from typing import Any

import click

from dualdob.app import api
from dualdob.app.figures import plot_rejection, shown_designs
from dualdob.errors import ModelFileError
from dualdob.firmware.targets import TUNE_TARGETS, target_help
from dualdob.fleet.shared import run_tune_fleet
from dualdob.platform import load_platform
from dualdob.plotting import check_image_path
from dualdob.psdfile import read_psd
from dualdob.sniff import expect
from dualdob.stages import stage
from dualdob.tuning import RunOptions, TuneSpec

from .optionnames import option_namer
from .options import echo_json, json_option, platform_option
from .promise_table import promise_lines
from .quantities import parse_band
from .tune_summary import summary_lines

__all__ = ["command", "NO_MODEL_MESSAGE", "forced_line"]

_log = logging.getLogger("dualdob.tune")

#: TuneSpec's defaults: the one place the option defaults come from.
_D = TuneSpec()
#: RunOptions' defaults (the search's starts, budget and certificate).
_R = RunOptions()
_SPEC_FIELDS = {f.name for f in fields_of(TuneSpec)}
_RUN_FIELDS = {f.name for f in fields_of(RunOptions)} - {"stages"}

#: What ``dualdob tune`` says (exit 2) in a folder without model.json and without --model.
NO_MODEL_MESSAGE = ("no model.json here: run `dualdob identify sweep.h5` first, or pass --model platform to tune on "
                    "the platform file's own models")


def _db_or_none(x: float) -> float:
    return x if math.isfinite(x) else float("inf")


def _resolve_model(model: str | None) -> tuple[str, str]:
    """The ``--model`` value to tune on and the first line that says which models those are."""
    if model == "platform":
        return "platform", "models: the platform file's own (--model platform)"
    if model is None:
        if not Path("model.json").is_file():
            raise ModelFileError(NO_MODEL_MESSAGE)
        model = "model.json"
        expect(model, {"model"}, "tune (./model.json, the default --model)")
        return model, "models: ./model.json (identified; the default --model; --model platform for the platform's own)"
    if not Path(model).exists():
        raise ModelFileError(f"{model}: model file not found; run `dualdob identify sweep.h5` to write one, or pass "
                             "--model platform")
    expect(model, {"model"}, "tune --model")
    return model, f"models: {model} (identified)"


def _band_text(band: tuple[float, float]) -> str:
    return f"{band[0]:g}-{band[1]:g}Hz"


@click.command("tune")
@click.option("--band", "band_hz", default=_band_text(_D.band_hz), show_default=True,
              help="Design band LOW-HIGH with unit (1-20Hz, 1Hz-20Hz, 0.5-2kHz).")
@click.option("--model", "model", default=None,
              help="model.json from 'dualdob identify' [default: ./model.json], or 'platform' for the platform "
                   "file's own models.")
@platform_option
@click.option("-o", "--output", "out_path", type=click.Path(dir_okay=False), default="design.json", show_default=True,
              help="Output design file.")
@click.option("--family", type=click.Choice(["paper", "fixed-order"]), default=_D.family, show_default=True,
              help="Compensator family: fixed denominators with free numerators (the default: it does best), or "
                   "the paper's forms (Eqs. 39-40).")
@click.option("--order", type=int, default=_D.order, help="Order N of the fixed-order family (default 3).")
@click.option("--max-inband-excess-db", type=float, default=_D.max_inband_excess_db, show_default=True,
              help="In band, 20log10|E_dual/E_0| <= this [dB].")
@click.option("--max-inband-depth-db", type=float, default=_D.max_inband_depth_db, show_default=True,
              help="In band, 20log10|E_dual/E_0| >= -this [dB] (no frequency credited with more; 'inf' drops it).")
@click.option("--out-band-tol-db", type=float, default=_D.out_band_tol_db, show_default=True,
              help="Outside the band, 20log10|E_dual/E_0| <= this [dB].")
@click.option("--peak-db", type=float, default=_D.peak_db, show_default=True,
              help="20log10|E_dual| <= this everywhere [dB].")
@click.option("--small-gain-margin", type=float, default=_D.small_gain_margin, show_default=True,
              help="Both small-gain ratios (model and measured FRF) <= 1 - margin.")
@click.option("--acc-dob-limit", type=float, default=_D.acc_dob_limit, show_default=True,
              help="|1 - Ga~ Cfa| <= this where attainable (Re Ga~ >= 0, up to the band top); 'inf' drops it.")
@click.option("--max-noise-increase-db", type=float, default=_D.max_noise_increase_db, show_default=True,
              help="White-noise LOS RMS (accelerometer, gyro, CCD; 10 s record) at most this many dB above the "
                   "three loops' ('inf': off; the prediction is always reported).")
@click.option("--coef-bound", type=float, default=_D.coef_bound, show_default=True,
              help="Box on the scaled linear coefficients |x_i| of Cfa (reported when reached; wider finds deeper "
                   "designs for more search time).")
@click.option("--robust-ka", type=float, default=_D.robust_ka, show_default=True,
              help="Small-gain rows also on plants with Ka x (1 +- this) (vertices of the robustness set; 0 drops).")
@click.option("--robust-wn", type=float, default=_D.robust_wn, show_default=True, help="... and wn x (1 +- this).")
@click.option("--robust-xi", type=float, default=_D.robust_xi, show_default=True, help="... and xi x (1 +- this).")
@click.option("--robust-latency", "robust_latency_frames", type=int, default=_D.robust_latency_frames, show_default=True,
              help="... and the CCD latency +- this many frames.")
@click.option("--robust-margin", type=float, default=_D.robust_margin, show_default=True,
              help="On the robustness set both small-gain ratios <= 1 - this (a stability certificate for the "
                   "perturbed plants, with less margin than the nominal model's).")
@click.option("--min-disk-gm-db", type=float, default=None,
              help="Disk gain margin at each break point u, r_a, v >= this [dB] (balanced disk margin). "
                   "[default: 6 dB, or the three loops' own disk margin at a point when lower] One disk alpha "
                   "holds both goals: the larger of the two alphas is enforced (6 dB alone means 36.9 deg).")
@click.option("--min-disk-pm-deg", type=float, default=None,
              help="Disk phase margin at each break point >= this [deg]. [default: 30 deg, or the three "
                   "loops' own when lower; with the 6 dB default the binding goal is alpha = 0.666, i.e. 36.9 deg]")
@click.option("--acc-only-excess-db", type=float, default=_D.acc_only_excess_db, show_default=True,
              help="Fallback with the position observer off (Cfp = 0): in band 20log10|E_acc/E_0| <= this [dB] "
                   "('inf': reported only). The design must also stay stable with Cfa = 0.")
@click.option("--firmware-format", type=click.Choice(list(TUNE_TARGETS)),
              default=_D.firmware_format, show_default=True,
              help="Firmware target: the design must pass 'dualdob export's measured-accuracy check of the "
                   "realisation this target runs (it also sets the notch search box's lower edge). "
                   + target_help(with_none=True))
@click.option("--objective", type=click.Choice(["band", "jitter"]), default=_D.objective, show_default=True,
              help="band: band average of 20log10|E_dual/E_0|; jitter: predicted LOS RMS under "
                   "--disturbance-psd plus the sensors' white noise.")
@click.option("--disturbance-psd", "disturbance_psd", type=click.Path(dir_okay=False), default=None,
              help="Base-motion spectrum, CSV freq_hz, psd with a '# dualdob-psd: quantity = ..., unit = ...' "
                   "header (docs/jitter.md); the jitter budget is reported when given.")
@click.option("--starts", type=int, default=_R.starts, show_default=True,
              help="Local refinements of the multi-start search (a count, so that the result does not depend on "
                   "the machine's speed or load).")
@click.option("--budget-s", type=float, default=_R.budget_s, show_default=True,
              help="Safety cap on the search's wall time [s]: no new refinement starts after it.")
@click.option("--certificate", type=click.Choice(["cone", "kkt"]), default=_R.certificate, show_default=True,
              help="What certifies the design: cone = one cone program (cvxpy + Clarabel) whose duals are reported, "
                   "checked against the KKT multipliers of the exact problem (scipy nnls); kkt = the KKT "
                   "multipliers only (no cvxpy, faster). The design is the same.")
@click.option("--force", is_flag=True, default=_R.force,
              help="Write the design even when, after the exchange loop, it still exceeds a bound between the tuning "
                   "grid's points by more than the dense check's tolerance (1e-3 dB, or 1e-3 of a ratio's limit); "
                   "design.json marks it (dense_check.forced) and the printout says FORCED. Without it such a design "
                   "is refused (exit 2).")
@json_option
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write E_0, E_acc, E_dual (paper and tuned) and |1 - Ga~ Cfa| to this image.")
@click.option("--fleet", "fleet", default=None, help="One design for the lot of a `dualdob fleet run` folder: every "
              "identified unit (outliers excluded) in the robust set, its cost against each unit's own design reported.")
def command(model: str | None, platform_path: str | None, out_path: str, as_json: bool, plot_path: str | None,
            fleet: str | None, **fields: Any) -> None:
    """Tune Cfa (notch) and Cfp (lead-lag) to minimise the band-average of 20log10|E_dual/E_0|.

    Reads ./model.json (what 'dualdob identify' writes) unless --model says otherwise;
    '--model platform' tunes on the platform file's own models. A screening and a
    multi-start SLSQP search (scipy) over the notch frequency, notch damping, lag corner and
    numerator coefficients finds the design; one cone program (cvxpy + Clarabel) at that
    point certifies it: its dual values, one multiplier per active constraint row, are
    reported and checked against the KKT multipliers of the exact problem (scipy nnls),
    see docs/tuning.md. Every constraint is checked on the exact loop algebra (and
    re-checked on 20 000 points), the white-noise LOS RMS is predicted, and the nominal
    multi-rate loop must be stable. Writes design.json.

    \b
    Example:
      dualdob identify sweep.h5 && dualdob tune --band 1-20Hz
      dualdob tune --band 1-20Hz --model platform -o design.json --plot rejection.png
      dualdob tune --band 1Hz-20Hz --family fixed-order --order 3 --json
    """
    _tune(model, platform_path, out_path, as_json, plot_path, fleet, fields)


def flag_of(field: str) -> str | None:
    """The ``dualdob tune`` flag of a :class:`TuneSpec` or :class:`RunOptions` field (None: none)."""
    return option_namer(("tune",), command)(field)


def _spec_and_options(fields: dict[str, Any]) -> tuple[TuneSpec, RunOptions, str]:
    """The specification and run options of the command's option values, and the band as typed."""
    band = fields["band_hz"]
    spec = {k: v for k, v in fields.items() if k in _SPEC_FIELDS}
    for k in ("max_inband_depth_db", "acc_dob_limit"):   # NaN, like 'inf', drops the bound
        spec[k] = _db_or_none(spec[k])
    spec["band_hz"] = parse_band(band, "--band")
    spec["disturbance_psd"] = _read_psd(fields["disturbance_psd"])
    run = RunOptions(**{k: v for k, v in fields.items() if k in _RUN_FIELDS})
    return TuneSpec(**spec), run, band


def _tune(model: str | None, platform_path: str | None, out_path: str, as_json: bool, plot_path: str | None,
          fleet: str | None, fields: dict[str, Any]) -> None:
    spec, run_options, band = _spec_and_options(fields)
    run_options.validate()
    if plot_path:
        check_image_path(plot_path)
    if fleet:
        model_arg, first_line = model, f"models: every identified unit of {fleet} (--fleet)"
    else:
        model_arg, first_line = _resolve_model(model)
    click.echo(first_line, err=as_json)
    platform = load_platform(platform_path)
    if fleet:  # one design for a lot: dualdob.fleet.shared puts every unit's plant in the robust set
        run_tune_fleet(fleet, platform, spec, out_path, run_options=run_options, model=model,
                       options={**spec.to_dict(), "band": band, **run_options.to_dict()})
        return
    spec_fields = {f.name: getattr(spec, f.name) for f in fields_of(TuneSpec) if f.name != "band_hz"}
    tuned = api.tune(model_arg, platform=platform, band_hz=spec.band_hz, path=out_path, options=run_options,
                     record={"band": band, "certificate": run_options.certificate}, **spec_fields)
    run = tuned.run
    for note in run.inputs.notes:   # what the tuner supplied that the model file did not hold
        click.echo(note, err=as_json)
    if tuned.record.robust_set:     # the confidence region, or the box and why
        click.echo(tuned.record.robust_set.get("line", ""), err=as_json)
    if plot_path:
        with stage(_log, f"plot {plot_path}"):
            plot_rejection(plot_path, run.inputs.platform, shown_designs(run.inputs.platform, run.result.design),
                           band_hz=spec.band_hz, title="dualdob tune: disturbance rejection (models tuned on)")
    if as_json:
        echo_json(tuned.document)
        return
    for line in [*summary_lines(tuned.record, run, platform.name, flag_of), *promise_lines(tuned.record)]:
        click.echo(line)
    if run.result.forced:
        click.echo(forced_line(run.result.exchange))
    click.echo(f"wrote {out_path}" + (f" and {plot_path}" if plot_path else ""))


def forced_line(rec: Any) -> str:
    """The printout's line of a design written by ``--force`` beyond the dense check's tolerance."""
    w = rec.after
    return (f"FORCED (--force): the design exceeds a bound between the tuning grid's points: {w.describe()} after "
            f"{rec.rounds} exchange round(s); design.json marks it (dense_check.forced)")


def _read_psd(path: str | None):  # noqa: ANN202
    """``--disturbance-psd``: the spectrum, or None."""
    if path is None:
        return None
    expect(path, {"table"}, "tune --disturbance-psd")
    return read_psd(path)
