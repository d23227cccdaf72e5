"""``dualdob report``: one self-contained HTML file of a working folder's results."""

from __future__ import annotations

import logging

import click

from dualdob.app.report import build_report, load_report_inputs
from dualdob.atomic import write_text_atomic
from dualdob.platform import load_platform
from dualdob.stages import stage

from .optionnames import running_names
from .options import platform_option

__all__ = ["command"]


@click.command("report")
@click.option("-d", "--dir", "folder", type=click.Path(exists=True, file_okay=False), default=".", show_default=True,
              help="Working folder holding model.json, design.json, verify.json, sweep.h5 (each optional).")
@click.option("--model", "model_path", default=None, help="model.json (default: FOLDER/model.json if present).")
@click.option("--design", "design_path", default=None, help="design.json (default: FOLDER/design.json if present).")
@click.option("--verify", "verify_path", default=None,
              help="verify --json output whose settings the time-domain section reuses (default: FOLDER/verify.json).")
@click.option("--sweep", "sweep_path", default=None, help="sweep.h5 whose /truth is shown beside the fit.")
@platform_option
@click.option("-o", "--output", "out_path", type=click.Path(dir_okay=False), default="report.html", show_default=True,
              help="HTML file to write (atomically).")
def command(folder: str, model_path: str | None, design_path: str | None, verify_path: str | None,
            sweep_path: str | None, platform_path: str | None, out_path: str) -> None:
    """Write a self-contained HTML report: a verdict first (stable, constraints met, band figures,
    margins, predicted jitter), then the fits with their warnings, rejection curves, |1 - Ga~ Cfa|,
    time-domain errors, the Table-1 comparison, constraint margins and the exported coefficients.

    \b
    Example:
      dualdob report --dir out -o out/report.html
    """

    log = logging.getLogger("dualdob.report")
    platform = load_platform(platform_path)
    with stage(log, f"read the inputs in {folder}"):
        inp = load_report_inputs(platform, folder, model_path=model_path, design_path=design_path,
                                 verify_path=verify_path, sweep_path=sweep_path)
    with stage(log, "verdict, figures, time-domain runs and coefficients") as st:
        html = build_report(inp, name=running_names())
        st.note = f"{len(html) / 1e3:.0f} kB"
    with stage(log, f"write {out_path}"):
        write_text_atomic(out_path, html)
    parts = [n for n, v in (("model", inp.model), ("design", inp.design), ("verify", inp.verify_settings)) if v is not None]
    click.echo(f"wrote {out_path} ({len(html) / 1e3:.0f} kB; from {', '.join(parts) or 'the platform only'})")
