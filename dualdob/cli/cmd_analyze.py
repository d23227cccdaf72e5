"""``dualdob analyze``: rejection, observer bounds, stability and margins of a design."""

from __future__ import annotations

import logging

import click
import numpy as np

from dualdob.app import api
from dualdob.app.figures import plot_rejection, shown_designs
from dualdob.loops.analysis import db
from dualdob.platform import load_platform
from dualdob.plotting import check_image_path
from dualdob.stages import stage

from .options import design_from_cli, echo_json, json_option, platform_option, shown_path
from .quantities import parse_freqs

__all__ = ["command"]

_log = logging.getLogger("dualdob.analyze")


@click.command("analyze")
@platform_option
@click.option("--design", "design_spec", default="paper", show_default=True,
              help="A design named in the platform file, or a design.json path.")
@click.option("--freqs", default="1,2,3,10", show_default=True, help="Comma-separated frequencies [Hz].")
@json_option
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), default=None,
              help="Write the rejection curves and |1 - Ga~ Cfa| to this image.")
def command(platform_path: str | None, design_spec: str, freqs: str, as_json: bool, plot_path: str | None) -> None:
    """Disturbance rejection of NO-DOB, ACC-DOB and Dual-DOB from the exact loop algebra.

    \b
    Example:
      dualdob analyze --design paper --freqs 1,2,3,10
      dualdob analyze --design design.json --json
    """
    if plot_path:
        check_image_path(plot_path)
    f = parse_freqs(freqs)
    platform = load_platform(platform_path)
    design = design_from_cli(design_spec, platform, "analyze --design")
    with stage(_log, "loop algebra, small-gain ratios, margins, continuous and multi-rate stability") as st:
        res = api.analyze(design, platform=platform, freqs_hz=f)
        st.note = "stable" if res.stability.stable and res.multirate.stable else "UNSTABLE"
    if plot_path:
        with stage(_log, f"plot {plot_path}"):
            plot_rejection(plot_path, platform, shown_designs(platform, design, with_paper=False),
                           title=f"Disturbance rejection, design '{res.design_name}'")
    if as_json:
        echo_json(res.to_json())
        return
    r = res.response
    e0, ea, ed = db(r.E0), db(r.Eacc), db(r.Edual)
    click.echo(f"platform {platform.name} ({shown_path(platform.source)}); design '{res.design_name}'")
    click.echo(f"delays: CCD {res.blocks.delay_s * 1e3:.2f} ms, observer model {res.blocks.model_delay_s * 1e3:.2f} ms, "
               f"actuator hold {res.blocks.plant_delay_s * 1e3:.2f} ms"
               + (f", plant dead time {res.blocks.Ga_delay_s * 1e3:.3g} ms" if res.blocks.Ga_delay_s else ""))
    click.echo("")
    click.echo(f"{'f [Hz]':>8} {'|E0| dB':>9} {'|Eacc| dB':>10} {'|Edual| dB':>11} {'acc-E0':>8} {'dual-E0':>8}")
    for fi, a, b, c in zip(res.freqs_hz, e0, ea, ed):
        click.echo(f"{fi:8.3g} {a:9.2f} {b:10.2f} {c:11.2f} {b - a:8.2f} {c - a:8.2f}")
    click.echo("")
    click.echo(f"max small-gain ratio |Cfp||DB - Gp~D~A|/|P0| = {res.small_gain_max:.4f} at {res.small_gain_freq_hz:.3g} Hz"
               f" ({'<' if res.small_gain_max < 1 else '>='} 1)")
    click.echo(f"max |(Ga - Ga~)Cfa|/|P3|             = {res.small_gain_acc_max:.4g} at {res.small_gain_acc_freq_hz:.3g} Hz")
    click.echo(f"max |1 - Ga~ Cfa|                    = {res.acc_dob_max:.4f} ({20 * np.log10(res.acc_dob_max):+.2f} dB) "
               f"at {res.acc_dob_freq_hz:.3g} Hz")
    st = res.stability
    click.echo(f"closed loop: {'STABLE' if st.stable else 'UNSTABLE'} (max Re(pole) = {st.max_real_part:.4g} rad/s; {st.method})")
    mr = res.multirate
    click.echo(f"multi-rate discrete loop: {'STABLE' if mr.stable else 'UNSTABLE'} (spectral radius over one CCD frame "
               f"{mr.spectral_radius:.6f})")
    click.echo("margins (dual-DOB | three loops):")
    for k in ("acceleration", "velocity", "position"):
        m, m3 = res.margins[k], res.margins_three_loop[k]
        click.echo(f"  {k:12s} GM {m.gain_margin_db:7.2f} dB @ {m.phase_crossover_hz:7.3g} Hz, PM {m.phase_margin_deg:7.2f} deg @ "
                   f"{m.gain_crossover_hz:7.3g} Hz | GM {m3.gain_margin_db:7.2f} dB, PM {m3.phase_margin_deg:7.2f} deg")
    click.echo("  (the classical acceleration-loop margins are meaningless: Ga's double zero at s = 0 makes")
    click.echo("   L_a = Ga (Ca + Cfa)/(1 - Ga~ Cfa) vanish at DC with a phase near +180 deg, so its low-frequency")
    click.echo("   crossings say nothing about robustness of the closed loop; read the disk margins below)")
    click.echo("disk margins, balanced (alpha = 1/max|S - 1/2|; gain and phase varied together), loop broken at")
    click.echo("  u = acceleration command, r_a = acceleration reference (Cv output), v = velocity command (Cp + Cfp output):")
    click.echo(f"  {'point':5s} {'alpha':>6} {'GM dB':>6} {'PM deg':>7} {'@ Hz':>7} | three loops: {'alpha':>6} {'GM dB':>6} {'PM deg':>7}")
    for k in ("u", "r_a", "v"):
        d, d3 = res.disk[k], res.disk_three_loop[k]
        click.echo(f"  {k:5s} {d.alpha:6.3f} {d.gain_margin_db:6.2f} {d.phase_margin_deg:7.2f} {d.freq_hz:7.3g} | "
                   f"             {d3.alpha:6.3f} {d3.gain_margin_db:6.2f} {d3.phase_margin_deg:7.2f}")
    if plot_path:
        click.echo(f"wrote {plot_path}")
