"""``dualdob identify``: FRFs and fits of Ga~ and Gp~ from a sweep file, UFF 58, a MAT-file, CSV time
series or an FRF table; validation on a second data set; several experiments merged."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import click
import numpy as np

from dualdob.errors import SpecificationError, collect_warnings
from dualdob.modelfile import MODEL_SCHEMA, platform_stamp, write_model
from dualdob.platform import load_platform
from dualdob.sweepfile import Experiment, SweepFile, read_sweep
from dualdob.sysid import DistortionSummary, identify
from dualdob.sysid.frf import estimate_frf
from dualdob.sysid.gaform import fit_ga_form
from dualdob.sysid.gpform import GP_FORMS, fit_gp_form
from dualdob.sysid.merge import merge_frfs, merge_report
from dualdob.sysid.mimo import mimo_channel, mimo_frf
from dualdob.sysid.plot import plot_fit
from dualdob.sysid.sources import describe_input, read_input, read_mimo_record
from dualdob.sysid.structures import parse_structure
from dualdob.sysid.validate import validate

from .identify_options import IdentifyOptions, parse_options
from .optionnames import in_flags, running_names
from .options import echo_json, json_option, platform_option

__all__ = ["command"]


@click.command("identify")
@click.argument("input_paths", metavar="INPUT...", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", default="model.json", show_default=True, type=click.Path(dir_okay=False),
              help="Where to write model.json.")
@click.option("--plot", "plot_path", default=None, type=click.Path(dir_okay=False),
              help="Write Bode plots of data (2-sigma bars) and fits, with residuals, to this image.")
@json_option
@platform_option
@click.option("--list", "list_only", is_flag=True, help="Print what each INPUT holds (records, variables, columns) and exit.")
@click.option("--record", default=None, help="UFF: the FRF record index N, or IN,OUT indices of the input and output time records.")
@click.option("--rsp", default=None, help="UFF: response DOF NODE:DIR of the record to read, e.g. 1:3.")
@click.option("--ref", default=None, help="UFF: reference DOF NODE:DIR of the record to read, e.g. 1:3.")
@click.option("--averages", type=click.IntRange(min=1), default=None,
              help="UFF FRF with a coherence record: number of averages, for the line variance |H|^2 (1 - coh)/(coh n).")
@click.option("--var", "var_items", multiple=True, metavar="KEY=NAME",
              help="MAT: variable names, e.g. --var input=u_V --var output=acc --var fs=Fs (keys: input, output, fs, "
                   "freq, frf, coherence, variance, steps).")
@click.option("--steps", "steps_paths", multiple=True, type=click.Path(dir_okay=False),
              help="Stepped sine outside a sweep file: table of freq_hz, start, stop (settled window of each step, "
                   "samples); with --merge, once for all INPUTs or once per INPUT in order.")
@click.option("--validate-steps", "validate_steps", default=None, type=click.Path(dir_okay=False),
              help="Step table of the --validate data when it is not that of INPUT (default: --steps).")
@click.option("--validate", "validate_path", default=None, type=click.Path(dir_okay=False),
              help="Validation data (read with the same options): fit %, residual per band, whiteness and independence into model.json.")
@click.option("--merge", "merge", is_flag=True, help="Fit one model to all INPUTs (each experiment with its own variance).")
# model structures (dualdob.sysid.structures, gaform, gpform, acceptance)
@click.option("--ga-form", default="paper", show_default=True, metavar="FORM",
              help="Ga~ structure: paper Ka s^2/((s^2/wn^2+2 xi s/wn+1)(Ta s+1)); modes:N[+spring][+lag][+delay] "
                   "(rigid body or spring with N anti-resonance/resonance pairs; two-mass: modes:1); "
                   "rational:NP/NZ[+delay] (as tfest); auto (by BIC, or the --validate residual; says why).")
@click.option("--gp-form", default="auto", show_default=True, metavar="FORM",
              help="Gp~ structure: lag2 K/(s(T1 s+1)(T2 s+1)), resonant K/(s(s^2/wv^2+2 xv s/wv+1)), rational:NP/NZ "
                   "(of w/v, Gp~ = R/s), derived (from Ga~ and the platform's Ca, Cv; used without velocity data "
                   "when --platform is given), auto (by BIC, says why).")
@click.option("--force", is_flag=True, help="Write a fit that is refused (relative residual, systematic residuals "
                                             "or parameters outside their domain), with the warning.")
@click.option("--frf", "is_frf", is_flag=True,
              help="INPUT is an FRF table: freq_hz, re, im[, coherence[, variance]].")
@click.option("--fs", "fs_hz", default=None,
              help="Sampling rate of time series that carry none (CSV, MAT without fs), e.g. 5000 or 5kHz; "
                   "with --frf, for --sampling zoh.")
@click.option("--input-col", default="0", show_default=True,
              help="CSV: input column (0-based index or header name); with --mimo, a comma-separated list.")
@click.option("--output-col", default="1", show_default=True,
              help="CSV: output column (0-based index or header name); with --mimo, a comma-separated list.")
@click.option("--reference-col", default=None,
              help="CSV of a closed-loop record: the reference (excitation) column; G is estimated as S_yr/S_ur.")
@click.option("--output-quantity", type=click.Choice(["acceleration", "velocity", "angle"]), default=None,
              help="What the output sensor measures (default: the experiment's own, or that of --output-unit); the "
                   "FRF is multiplied by (j w)^n on the lines to the experiment's object.")
@click.option("--output-unit", default=None,
              help="Unit of the output samples: rad, mrad, urad, deg, arcsec, m, mm, um, rad/s, deg/s, m/s, mm/s, "
                   "rad/s^2, deg/s^2, m/s^2, g, or mV/V with --output-sensitivity.")
@click.option("--output-sensitivity", default=None, help="A sensor read in volts: its sensitivity, e.g. 100mV/g.")
@click.option("--mimo", is_flag=True, help="The INPUTs are experiments of one square MIMO system (--input-col and "
                                            "--output-col list its channels): H = Y U^-1 per line, then --channel.")
@click.option("--channel", default=None, help="--mimo: OUT,IN (0-based positions in --output-col, --input-col) of the "
                                              "channel to identify.")
@click.option("--experiment", type=click.Choice(["acceleration", "velocity"]), default="acceleration", show_default=True,
              help="CSV/FRF: which object the data measure (acceleration: u -> a; velocity: v -> w).")
@click.option("--excitation", type=click.Choice(["chirp", "multisine", "noise", "stepped-sine"]), default="noise",
              show_default=True, help="Time series outside a sweep file: how the input was generated (stepped-sine needs --steps).")
@click.option("--period", "period_samples", type=int, default=None,
              help="Period of a periodic excitation [samples]: periodic DFT estimator instead of H1.")
@click.option("--lines-from", "lines_from", default=None, type=click.Path(dir_okay=False),
              help="Sweep-file skeleton from dualdob excite: take the period and the designed lines from it "
                   "(for a time series recorded outside a sweep file, e.g. a rig's CSV).")
@click.option("--band-ga", default=None, help="Fit band of Ga~, e.g. 1-200Hz (default: all usable lines).")
@click.option("--band-gp", default=None, help="Fit band of Gp~, e.g. 1-100Hz (default: all usable lines).")
@click.option("--fix-ta", "fix_ta", default=None, help="Fix Ta instead of fitting it: a time, e.g. 0.35ms (bare number: s).")
@click.option("--fit-gain", is_flag=True, help="Fit a gain K in Gp~.")
@click.option("--fit-delay", is_flag=True, help="Fit a dead time in Gp~.")
@click.option("--coherence-min", type=float, default=0.5, show_default=True, help="Exclude H1 lines with lower coherence.")
@click.option("--sampling", type=click.Choice(["auto", "zoh", "none"]), default="auto", show_default=True,
              help="Fit Ga~ through a zero-order hold at the data's fs (zoh) or as continuous (none); "
                   "auto: zoh for sweep-file time series and for any data with a rate (--fs) whose band reaches "
                   "fs/20, else none; lines converted by --output-quantity have the hold divided out instead.")
@click.option("--crosscheck-tol", type=float, default=0.10, show_default=True,
              help="Relative disagreement of the velocity cross-check that triggers a warning.")
def command(input_paths: tuple[str, ...], **kw: Any) -> None:
    """Estimate FRFs and fit Ga~ and Gp~ in the paper's forms, with 95 % intervals.

    INPUT is a dualdob.sweep HDF5 file (sweep.h5), a UFF 58 file (FRF or time records, ASCII or
    binary), a MATLAB .mat file (v5 or v7.3; --var names the variables), a CSV/ASCII time series
    (with --fs; --steps for stepped sine) or an FRF table (with --frf). Writes model.json
    (schema dualdob.model v1). Several INPUTs need --merge (one model from all of them).

    \b
    Example:
      dualdob identify sweep.h5 -o model.json --plot fit.png
      dualdob identify --list rig.uff
      dualdob identify rig.uff --record 0 --experiment acceleration
      dualdob identify rig.mat --var input=u --var output=acc --var fs=Fs
      dualdob identify data.csv --fs 5000 --excitation stepped-sine --steps steps.csv
      dualdob identify sweep.h5 --gp-form auto --validate sweep2.h5
      dualdob identify --merge sweep.h5 rig.uff
      dualdob identify robot_arm.dat --fs 100 --excitation multisine --period 1024 --band-ga 5-7 --sampling none
      dualdob identify rig.csv --fs 5000 --lines-from ms.h5      (ms.h5 from dualdob excite -o ms)
    """
    if kw["list_only"]:
        for p in input_paths:
            for line in describe_input(p):
                click.echo(line)
        return
    o = parse_options(input_paths, kw)
    platform = load_platform(o.platform_path)
    fitkw = o.fit.identify_kwargs(platform)
    if o.output is not None:
        fitkw["outputs"] = {o.read.experiment: o.output}
    val_src = None
    if o.validate_path:
        val_src = read_input(o.validate_path, replace(o.read, steps=o.validate_steps or o.steps[0]))
    fitkw.update(_structure_options(kw["ga_form"], kw["gp_form"], o.platform_path, val_src,
                                    {k: fitkw[k] for k in ("coherence_min", "period_samples")}))
    res, diag = _identified(o, fitkw)
    if val_src is not None:
        kw = {k: fitkw[k] for k in ("coherence_min", "period_samples")}
        vfrf = {n: estimate_frf(e, **kw) for n, e in val_src.sweep.experiments.items()}
        diag["validation"] = validate(res.model, val_src.sweep, vfrf, source=str(o.validate_path))
    model = replace(res.model, diagnostics=diag, platform=platform_stamp(platform))
    res = replace(res, model=model)
    _write(o, res, model, diag, platform.name)


def _identified(o: IdentifyOptions, fitkw: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Read the INPUTs and identify: one record, several merged, or a MIMO channel."""
    if o.mimo is not None:
        return _mimo(o, fitkw)
    sources = [read_input(p, replace(o.read, steps=st)) for p, st in zip(o.input_paths, o.steps)]
    if o.lines_from is not None:
        sources = [_with_design_lines(s, o.lines_from) for s in sources]
    hold = all(s.hold_known for s in sources)
    assumptions = dict(sources[0].info) if len(sources) == 1 else {f"input {i}": s.info for i, s in enumerate(sources)}
    if len(sources) == 1:
        res = identify(sources[0].sweep, assumptions=assumptions, hold_known=hold, **fitkw)
        return res, dict(res.model.diagnostics)
    res, merge_doc = _merged(sources, {**fitkw, "hold_known": hold}, assumptions)
    return res, {**res.model.diagnostics, "merge": merge_doc}


def _mimo(o: IdentifyOptions, fitkw: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """``--mimo``: ``H = Y U^-1`` per line over the INPUTs, then the chosen channel is identified."""
    m = o.mimo
    assert m is not None
    recs = [read_mimo_record(p, o.read, m.input_cols, m.output_cols) for p in o.input_paths]
    M = mimo_frf(recs, period_samples=o.fit.period_samples)
    exp = o.read.experiment
    E = mimo_channel(M, m.channel[0], m.channel[1], exp)
    sweep = SweepFile({exp: Experiment(exp, recs[0].fs_hz, o.read.excitation)}, source=" + ".join(o.input_paths))
    info = {"format": "MIMO experiments", "channel": {"output": m.channel[0], "input": m.channel[1]},
            "condition_number_of_U": [float(M.cond.min()), float(M.cond.max())], "n_snapshots": M.n_snapshots}
    res = identify(sweep, frfs={exp: E}, assumptions=info, hold_known=False, **fitkw)
    return res, dict(res.model.diagnostics)


def _write(o: IdentifyOptions, res: Any, model: Any, diag: dict[str, Any], platform_name: str) -> None:
    """model.json, the plot, and the text or JSON summary."""
    if o.dest.plot_path:
        plot_fit(o.dest.plot_path, res)
    write_model(o.dest.output, model, running_names())
    if o.dest.as_json:
        doc = {"schema": MODEL_SCHEMA, "output": o.dest.output, "warnings": res.warnings}
        for n in ("Ga", "Gp"):
            m = getattr(model, n)
            if m is not None:
                j = m.to_json()
                j.pop("frf", None)
                j.pop("lines_used", None)
                doc[n] = j
        doc["diagnostics"] = diag
        echo_json(doc)
        return
    _print_text(res, o.input_paths, platform_name, o.dest.output, o.dest.plot_path, diag)


def _with_design_lines(source: Any, skeleton_path: str) -> Any:
    """``source`` with the period and excited bins of the skeleton's experiment of the same name."""
    sk = read_sweep(skeleton_path)
    exps = {}
    for name, e in source.sweep.experiments.items():
        d = sk.experiments.get(name)
        if d is None or d.period_samples is None:
            raise SpecificationError(f"--lines-from {skeleton_path}: no designed multisine for the {name} experiment; "
                                     f"design one with dualdob excite --experiment {name}")
        if e.fs_hz is not None and abs(e.fs_hz - d.fs_hz) > 1e-9 * d.fs_hz:
            raise SpecificationError(f"--lines-from {skeleton_path}: designed at {d.fs_hz:g} Hz but the record is at "
                                     f"{e.fs_hz:g} Hz; pass the record's true rate (--fs) or design at it")
        exps[name] = replace(e, excitation="multisine", period_samples=d.period_samples, excited_bins=d.excited_bins)
    return replace(source, sweep=replace(source.sweep, experiments=exps))


def _structure_options(ga_form: str, gp_form: str, platform_path: str | None, val_src: Any,
                       kw: dict[str, Any]) -> dict[str, Any]:
    """identify's structure options: the forms checked, the validation FRFs for ``auto``, and whether
    a Gp~ may be derived without velocity data (only from a platform file the user named)."""
    if ga_form not in ("paper", "auto"):
        parse_structure(ga_form, option="ga_form")
    if gp_form not in GP_FORMS:
        parse_structure(gp_form, option="gp_form")
    out: dict[str, Any] = {"ga_form": ga_form, "derive_gp": platform_path is not None}
    if val_src is not None and "auto" in (ga_form, gp_form):
        out["validation_frfs"] = {n: estimate_frf(e, **kw) for n, e in val_src.sweep.experiments.items()}
    return out


def _quiet(fit: Any, *args: Any, **kw: Any) -> Any:
    """A fit whose warnings are not wanted (the per-experiment fits behind --merge's variances)."""
    with collect_warnings():
        return fit(*args, **kw)


def _merged(sources: list[Any], fitkw: dict[str, Any], assumptions: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Identify on the pooled FRFs of every source (:mod:`dualdob.sysid.merge`)."""
    kw = {k: fitkw[k] for k in ("coherence_min", "period_samples")}
    per: dict[str, list[tuple[str, Any]]] = {}
    for s in sources:
        for n, e in s.sweep.experiments.items():
            per.setdefault(n, []).append((s.sweep.source, estimate_frf(e, **kw)))

    def alone(name: str) -> Any:
        if name == "acceleration":
            return lambda E: _quiet(fit_ga_form, E, form=fitkw["ga_form"], band_hz=fitkw["band_ga_hz"])
        return lambda E: _quiet(fit_gp_form, E, form=fitkw["gp_form"], band_hz=fitkw["band_gp_hz"])

    frfs, parts, infos = {}, {}, {}
    for n, lst in per.items():
        frfs[n], parts[n], infos[n] = merge_frfs(lst, alone(n))
    fss = {e.fs_hz for s in sources for e in s.sweep.experiments.values()}
    first = sources[0].sweep
    # the experiment records give identify the sample rate (for --sampling zoh) and the truth
    exps = {n: next(s.sweep.experiments[n] for s in sources if n in s.sweep.experiments) for n in frfs}
    if len(fss) != 1 and fitkw["sampling"] == "zoh":
        raise SpecificationError("--sampling zoh with --merge needs every experiment at the same sample rate")
    sweep = SweepFile(exps, truth=first.truth, source=" + ".join(s.sweep.source for s in sources))
    res = identify(sweep, frfs=frfs, assumptions=assumptions, **fitkw)
    doc: dict[str, Any] = {}
    for name, exp in (("Ga", "acceleration"), ("Gp", "velocity")):
        m = getattr(res.model, name)
        if m is not None and exp in parts:
            doc[name] = merge_report(name, m, parts[exp], infos[exp])
    return res, doc


def _distortion_line(d: DistortionSummary) -> str:
    """``empty lines vs noise in 5-397 Hz (6 periods): odd +8.2 dB (98 lines), ... -> noise dominates``:
    printed whether or not the distortion dominates, since a level at the noise is the evidence
    that the record is linear at this amplitude."""
    kinds = ", ".join(f"{k} {v.ratio_db:+.1f} dB ({v.n_lines} lines)" if v.ratio_db is not None
                      else f"{k} above a zero noise ({v.n_lines} lines)" for k, v in d.kinds.items())
    return (f"empty lines vs noise in {d.band_hz[0]:.4g}-{d.band_hz[1]:.4g} Hz ({d.periods} periods): {kinds} -> "
            f"{'distortion dominates' if d.dominates else 'noise dominates'}")


def _print_text(res: Any, input_paths: tuple[str, ...], platform_name: str, output: str, plot_path: str | None,
                diag: dict[str, Any]) -> None:
    model = res.model
    click.echo(f"source {' + '.join(input_paths)}; platform {platform_name}")
    for name, E in res.frf.items():
        click.echo(f"{name}: {E.method}, {E.freq_hz.size} lines, {len(E.excluded)} excluded")
        for ex in list(E.excluded)[:5]:
            click.echo(f"    excluded {ex['freq_hz']:.4g} Hz: {ex['reason']}")
        if len(E.excluded) > 5:
            click.echo(f"    ... {len(E.excluded) - 5} more in {output}")
        if name in res.distortion:
            click.echo(f"    {_distortion_line(res.distortion[name])}")
    for name, oq in diag.get("output_quantity", {}).items():
        st = oq.get("slope_test")
        if oq.get("quantity") == name and oq.get("scale_to_si") == 1.0:
            continue
        click.echo(f"{name}: output {oq['quantity']} in {oq['unit']}, converted to the {name} object on the lines")
        if st:
            click.echo(f"    slope test: {st['slope_decades_per_decade']:+.2f} decades/decade over {st['band_hz'][0]:.3g}-"
                       f"{st['band_hz'][1]:.3g} Hz: behaves like {st['likely']}")
    smp = diag.get("sampling")
    if smp and smp.get("requested") == "auto" and not smp.get("hold_known"):
        click.echo(f"sampling: {in_flags(smp['why'])}")
    for n in ("Ga", "Gp"):
        m = getattr(model, n)
        if m is None:
            continue
        q = m.quality
        if "fit_band_hz" not in q:              # a derived Gp~ without velocity data
            click.echo(f"{n}~ = {m.form}   ({q.get('note', 'not fitted')})")
            continue
        click.echo(f"{n}~ = {m.form}   (band {q['fit_band_hz'][0]:.4g}-{q['fit_band_hz'][1]:.4g} Hz, "
                   f"{len(m.lines_used)} lines, chi2/dof {q['chi2_per_dof']:.3g})")
        for k, p in m.params.items():
            ci = "fixed" if p.ci95 is None else f"95% [{p.ci95[0]:.5g}, {p.ci95[1]:.5g}]"
            extra = "  (see note)" if p.note else ""
            click.echo(f"    {k:5s} = {p.value:<12.6g} {p.unit:10s} {ci}{extra}")
            if p.unit == "rad/s":
                click.echo(f"            ({p.value / (2 * np.pi):.5g} Hz)")
        acc = q.get("acceptance")
        if acc and acc.get("fit_percent") is not None:
            click.echo(f"    fit {acc['fit_percent']:.4g} %, median relative residual {100 * acc['median_rel_error']:.3g} %, "
                       f"runs test p = {acc['runs_p_value']:.2g}")
        if "form_choice" in q:
            click.echo(f"    structure chosen by --{n.lower()}-form auto: "
                       f"{in_flags(q['form_choice']['why'])}")
    for n, parts in diag.get("merge", {}).items():
        for p in parts:
            c = p.get("chi2_per_line")
            click.echo(f"merge {n}: {p['source']}: {p['n_lines_in_band']} lines, variance {p['variance']}, "
                       f"chi2/line vs merged model {c:.3g}" if c is not None else f"merge {n}: {p['source']}: no line in band")
    val = diag.get("validation")
    if val:
        for n in ("Ga", "Gp"):
            v = val.get(n)
            if not v:
                continue
            bands = ", ".join(f"{b['f_lo_hz']:.3g}-{b['f_hi_hz']:.3g} Hz {next(x for k, x in b.items() if 'rms' in k):.3g}"
                              for b in v["bands"])
            click.echo(f"validation {n} on {val['source']} ({v['n_lines']} lines): fit {v['fit_percent']:.2f} % (FRF); "
                       f"residual rms per band ({'relative' if 'relative' in v['residual'] else 'normalised'}): {bands}")
            t = v.get("time")
            src = t if t else v
            what = "time series" if t else "FRF lines"
            if t:
                click.echo(f"    time series: fit {t['fit_percent']:.2f} % ({t['n_samples']} samples)")
            for test in ("whiteness", "independence"):
                r = src[test]
                click.echo(f"    {test} ({what}, {r['lags']} lags): Q = {r['Q']:.3g} on {r['dof']} dof, p = "
                           f"{r['p_value']:.2g} -> {'passed' if r['passed'] else 'FAILED'}; max |r| {r['max_abs_r']:.3g}, "
                           f"{r['n_outside']} lag(s) outside the 99 % band {r['bound_99']:.3g}")
    if res.cross_check is not None:
        cc = res.cross_check
        click.echo(f"cross-check (velocity object from Ga~, Ca, Cv vs measured): max {100 * cc.max_rel_error:.2f} % "
                   f"at {cc.worst_freq_hz:.3g} Hz, rms {100 * cc.rms_rel_error:.2f} % -> {'OK' if cc.ok else 'WARNING'}")
    for w in res.warnings:
        click.echo(f"warning: {in_flags(w)}")
    click.echo(f"wrote {output}" + (f" and {plot_path}" if plot_path else ""))
