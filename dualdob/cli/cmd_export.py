"""``dualdob export``: the discrete DOB filters as a C header (CMSIS-DSP layouts) or JSON."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from dualdob.atomic import write_json_atomic, write_text_atomic
from dualdob.errors import DesignFileError
from dualdob.firmware import build_export, check_prefix, export_header, export_to_json, parse_formats
from dualdob.firmware.targets import DEFAULT_TARGET, TARGETS, target_help
from dualdob.platform import load_platform
from dualdob.sim.stability import require_stable
from dualdob.stages import stage

from .optionnames import in_flags
from .options import design_from_cli, platform_option

__all__ = ["command"]

_log = logging.getLogger("dualdob.export")


@click.command("export")
@click.argument("design_spec", required=False, metavar="[DESIGN_JSON]")
@click.option("--paper", is_flag=True, help="Export the platform's 'paper' design (Eqs. 39-40) instead of a file.")
@platform_option
@click.option("--target", "out_target", type=click.Choice(["c", "json"]), default="c", show_default=True,
              help="c: one C99 header; json: the same sections for other toolchains.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default=None,
              help="Output file [default: dualdob_coeffs.h, or dualdob_coeffs.json with --target json].")
@click.option("--format", "formats", default="f32,q31", show_default=True,
              help="CMSIS coefficient arrays to add among f32,q31,q15 (the f64 SOS and the _REF arrays of the C "
                   "reference are always written). An array that fails its check (overflow, pole radius, measured "
                   "accuracy) is left out and said; the --firmware-format target's array decides.")
@click.option("--firmware-format", "target", type=click.Choice(list(TARGETS)), default=DEFAULT_TARGET,
              show_default=True,
              help="Firmware target: the realisation the firmware runs, measured against float64 (a warning above "
                   "its bound, refused above 10x; its array is written even when --format omits it). "
                   + target_help())
@click.option("--prefix", default="DUALDOB", show_default=True,
              help="C identifier prefix of macros (upper case) and functions (lower case).")
@click.option("--controllers", is_flag=True, help="Also export the loop controllers Ca, Cv, Cp.")
@click.option("--allow-inexact", is_flag=True,
              help="Write the header even when a realisation differs from float64 by more than its refusal bound "
                   "(10x the warning bound: 1e-4 of the output peak for f32/q31 and the C reference, 1e-2 for q15); "
                   "the figures are printed as warnings and kept in the header comment.")
def command(design_spec: str | None, paper: bool, platform_path: str | None, out_target: str, output: str | None,
            formats: str, target: str, prefix: str, controllers: bool, allow_inexact: bool) -> None:
    """Discretise the design at the loop rates and write firmware coefficients.

    DESIGN_JSON is a design.json file (from 'dualdob tune') or a design named in the
    platform file (e.g. 'paper'). Without it, ./design.json is used if present; pass
    --paper to export the paper's design. The closed loop is checked first, as 'verify'
    checks it (multi-rate, on the platform's plant; a stability field in the file is not
    trusted): an unstable design is refused. Cfa and Cfa*Ga~ are discretised at the fast
    rate (Tustin prewarped at Cfa's notch), Cfp (Tustin prewarped at its corner) and
    Cfp*Gp~ (Tustin x zero-order hold) at the CCD rate, with the model delay as a ring
    buffer of whole frames. Every written format is checked for coefficient overflow and
    pole radius, and every realisation (CMSIS f32 DF2T and DF1, the C reference in float,
    CMSIS q31/q15 when written, the target's) is run on 4000 samples of seeded white noise
    against float64. The target's realisation (and the C reference's, which the DOB steps
    run): above its bound (1e-4 of the output peak; q15 1e-2) export warns, above 10x the
    bound it refuses (unless --allow-inexact); on error nothing is written. Any other CMSIS
    array above its bound is left out of the header, with a warning and a _OMITTED macro.

    The header carries, per filter, its input/output signals and units (CFA: a_m
    [rad/s^2] -> V; CFA_GA: u [V] -> V; CFP: th_m [rad] -> rad/s; CFP_GP: v [rad/s] ->
    rad/s), the sign convention (DOB outputs are subtracted from the controller outputs)
    and a plain-C99 reference in float (-D<PREFIX>_REAL=double for double). Per fast
    sample: u = <prefix>_acc_dob_step(&acc, Ca(r_a - a_m), a_m); clip u; write the DAC;
    <prefix>_acc_dob_update(&acc, u). Per CCD frame: dp = <prefix>_pos_dob_step(&pos,
    th_m, v_prev) with v_prev the previous frame's v; v = Cp(th_ref - th_m) - dp (the
    model delay D~ is a ring buffer of <PREFIX>_CFP_GP_DELAY_FRAMES entries inside pos).
    This is the timing 'dualdob verify --discrete' simulates. --firmware-format q15 cannot
    hold the reference platform (CFA_GA's 0.997 pole pair; the one-line error says why).

    \b
    Example:
      dualdob export --paper --target c -o dualdob_coeffs.h
      dualdob export design.json --format f32,q31,q15 --prefix MIRROR --controllers
      dualdob export design.json --target json -o dualdob_coeffs.json
    """
    check_prefix(prefix)
    fmts = parse_formats(formats)
    platform = load_platform(platform_path)
    if paper and design_spec:
        raise DesignFileError(f"both --paper and a design ({design_spec}) given; pass one of them")
    if paper:
        spec = "paper"
    elif design_spec:
        spec = design_spec
    elif Path("design.json").exists():
        spec = "design.json"
    else:
        raise DesignFileError("no design given and no ./design.json; run 'dualdob tune', pass a design.json, or use --paper")
    with stage(_log, f"read design {spec}"):
        design = design_from_cli(spec, platform, "export")
    with stage(_log, "check the closed loop (multi-rate, as verify)"):
        require_stable(platform, design)     # the file's own stability field is not evidence
    out = output or ("dualdob_coeffs.h" if out_target == "c" else "dualdob_coeffs.json")
    policy = "warn" if allow_inexact else "refuse"
    with stage(_log, f"discretise, quantise ({','.join(fmts)}; target {target}) and check the filters") as st:
        if out_target == "c":
            res = export_header(platform, design, formats=fmts, prefix=prefix, include_controllers=controllers,
                                on_inexact=policy, target=target)
        else:
            res = build_export(platform, design, formats=fmts, include_controllers=controllers, on_inexact=policy,
                               target=target)
        st.note = f"{len(res.filters)} filters, {sum(ef.num_stages for ef in res.filters)} biquad stages"
    with stage(_log, f"write {out}"):
        if out_target == "c":
            write_text_atomic(out, res.header_text)
        else:
            write_json_atomic(out, in_flags(export_to_json(res)))
    for w in res.warnings:
        click.echo(f"dualdob: warning: {in_flags(w)}", err=True)
    tgt = TARGETS[res.target]
    click.echo(f"design '{design.name}' on platform '{platform.name}': formats {','.join(res.formats)}; "
               f"firmware target {tgt.name} (runs the {tgt.array} arrays)")
    for ef in res.filters:
        gone = res.omitted.get(ef.key, ())
        shifts = ", ".join(f"{f} postShift {ef.formats[f].post_shift}" for f in res.formats
                           if f in ("q31", "q15") and f not in gone)
        click.echo(f"  {ef.key:7s} {ef.filter.fs_hz:6g} Hz  {ef.num_stages} stage(s)  pole radius {ef.worst_radius['f64']:.6f}"
                   + (f"  {shifts}" if shifts else "")
                   + (f"  delay {ef.filter.delay_samples} frames" if ef.filter.delay_samples else "")
                   + (f"  CMSIS {', '.join(gone)} array(s) left out (fail their check)" if gone else ""))
        click.echo("          measured vs float64: " + ", ".join(
            f"{r} {c.error:.1e}" + ("" if c.ok else "!") for r, c in ef.measured.items()))
    click.echo("          ('!': above the bound; test signal: 4000 samples of seeded white noise)")
    click.echo(f"wrote {out}")
