"""``dualdob export``: the discrete DOB filters as a C header (CMSIS-DSP layouts) or JSON."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from dualdob.atomic import write_json_atomic, write_text_atomic
from dualdob.errors import DesignFileError
from dualdob.platform import load_platform
from dualdob.stages import stage

from .options import design_from_cli, platform_option

__all__ = ["command"]

_log = logging.getLogger("dualdob.export")


@click.command("export")
@click.argument("design_spec", required=False, metavar="[DESIGN_JSON]")
@click.option("--paper", is_flag=True, help="Export the platform's 'paper' design (Eqs. 39-40) instead of a file.")
@platform_option
@click.option("--target", type=click.Choice(["c", "json"]), default="c", show_default=True,
              help="c: one C99 header; json: the same sections for other toolchains.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False), default=None,
              help="Output file [default: dualdob_coeffs.h, or dualdob_coeffs.json with --target json].")
@click.option("--format", "formats", default="f32,q31", show_default=True,
              help="Coefficient formats among f64,f32,q31,q15,ref32 (f64 SOS, the _REF realisation and f32 CMSIS "
                   "arrays are always written; ref32 makes _REF in float32 the target: a CMSIS f32 array that fails "
                   "its check is then left out, and said, instead of refused).")
@click.option("--prefix", default="DUALDOB", show_default=True,
              help="C identifier prefix of macros (upper case) and functions (lower case).")
@click.option("--controllers", is_flag=True, help="Also export the loop controllers Ca, Cv, Cp.")
@click.option("--allow-inexact", is_flag=True,
              help="Write the header even when a realisation differs from float64 by more than its refusal bound "
                   "(10x the warning bound: 1e-4 of the output peak for f32/q31 and the C reference, 1e-2 for q15); "
                   "the figures are printed as warnings and kept in the header comment.")
def command(design_spec: str | None, paper: bool, platform_path: str | None, target: str, output: str | None,
            formats: str, prefix: str, controllers: bool, allow_inexact: bool) -> None:
    """Discretise the design at the loop rates and write firmware coefficients.

    DESIGN_JSON is a design.json file (from 'dualdob tune') or a design named in the
    platform file (e.g. 'paper'). Without it, ./design.json is used if present; pass
    --paper to export the paper's design. Cfa and Cfa*Ga~ are discretised at the fast
    rate (Tustin prewarped at Cfa's notch), Cfp (Tustin prewarped at its corner) and
    Cfp*Gp~ (Tustin x zero-order hold) at the CCD rate, with the model delay as a ring
    buffer of whole frames. Every written format is checked for coefficient overflow and
    pole radius, and every realisation (CMSIS f32 DF2T and DF1, the C reference in float,
    CMSIS q31/q15 when written) is run on 4000 samples of seeded white noise against float64:
    above its bound (1e-4 of the output peak; q15 1e-2) export warns, above 10x the bound it
    refuses (unless --allow-inexact); on error nothing is written.

    The header carries, per filter, its input/output signals and units (CFA: a_m
    [rad/s^2] -> V; CFA_GA: u [V] -> V; CFP: th_m [rad] -> rad/s; CFP_GP: v [rad/s] ->
    rad/s), the sign convention (DOB outputs are subtracted from the controller outputs)
    and a plain-C99 reference in float (-D<PREFIX>_REAL=double for double). Per fast
    sample: u = <prefix>_acc_dob_step(&acc, Ca(r_a - a_m), a_m); clip u; write the DAC;
    <prefix>_acc_dob_update(&acc, u). Per CCD frame: dp = <prefix>_pos_dob_step(&pos,
    th_m, v_prev) with v_prev the previous frame's v; v = Cp(th_ref - th_m) - dp (the
    model delay D~ is a ring buffer of <PREFIX>_CFP_GP_DELAY_FRAMES entries inside pos).
    This is the timing 'dualdob verify --discrete' simulates. q15 cannot hold the
    paper design (CFA_GA's 0.997 pole pair; the error explains why).

    \b
    Example:
      dualdob export --paper --target c -o dualdob_coeffs.h
      dualdob export design.json --format f32,q31,q15 --prefix MIRROR --controllers
      dualdob export design.json --target json -o dualdob_coeffs.json
    """
    # deferred: `dualdob --help` imports every command module; the domain (scipy) loads on use
    from dualdob.firmware import build_export, check_prefix, export_header, export_to_json, parse_formats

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
    out = output or ("dualdob_coeffs.h" if target == "c" else "dualdob_coeffs.json")
    policy = "warn" if allow_inexact else "refuse"
    with stage(_log, f"discretise, quantise ({','.join(fmts)}) and check the filters") as st:
        if target == "c":
            res = export_header(platform, design, formats=fmts, prefix=prefix, include_controllers=controllers,
                                on_inexact=policy)
            filters, written, warns, omitted = res.filters, res.formats, res.warnings, res.omitted
        else:
            b = build_export(platform, design, formats=fmts, include_controllers=controllers, on_inexact=policy)
            filters, written, warns, omitted = b.filters, b.formats, b.warnings, b.omitted
        st.note = f"{len(filters)} filters, {sum(ef.num_stages for ef in filters)} biquad stages"
    with stage(_log, f"write {out}"):
        if target == "c":
            write_text_atomic(out, res.header_text)
        else:
            write_json_atomic(out, export_to_json(b))
    for w in warns:
        click.echo(f"dualdob: warning: {w}", err=True)
    click.echo(f"design '{design.name}' on platform '{platform.name}': formats {','.join(written)}"
               + (" (target: the _REF realisation in float32)" if "ref32" in fmts else ""))
    for ef in filters:
        shifts = ", ".join(f"{f} postShift {ef.formats[f].post_shift}" for f in written if f in ("q31", "q15"))
        click.echo(f"  {ef.key:7s} {ef.filter.fs_hz:6g} Hz  {ef.num_stages} stage(s)  pole radius {ef.worst_radius['f64']:.6f}"
                   + (f"  {shifts}" if shifts else "")
                   + (f"  delay {ef.filter.delay_samples} frames" if ef.filter.delay_samples else "")
                   + ("  CMSIS f32 array left out (not usable; run _REF)" if ef.key in omitted else ""))
        click.echo("          measured vs float64: " + ", ".join(
            f"{r} {c.error:.1e}" + ("" if c.ok else "!") for r, c in ef.measured.items()))
    click.echo("          ('!': above the bound; test signal: 4000 samples of seeded white noise)")
    click.echo(f"wrote {out}")
