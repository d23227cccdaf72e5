"""The demo pipeline of ``dualdob demo``: simulate -> identify -> tune -> verify -> export -> report.

Every step is a call of :mod:`dualdob.app.api` (or of the report); this module only orders them,
names the files and times the stages. The command (``dualdob/cli/cmd_demo.py``) prints the summary.
"""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from dualdob.atomic import write_json_atomic, write_text_atomic
from dualdob.errors import DualdobInputError
from dualdob.gaform import factor_ga
from dualdob.modelfile import platform_stamp, write_model
from dualdob.platform import Platform
from dualdob.sim.experiments import default_sweep_ranges_hz
from dualdob.sim.plots import plot_errors
from dualdob.stages import stage
from dualdob.sysid.plot import plot_fit

from . import api
from .bandfigures import band_figures
from .figures import plot_rejection, shown_designs
from .report import ReportInputs, build_report

__all__ = ["DEMO_FREQS_HZ", "DEMO_FILES", "DemoRun", "run_demo", "improvement_db", "demo_forms"]

_log = logging.getLogger("dualdob.demo")

#: Disturbance frequencies of the verification table [Hz] (the paper's Table 1).
DEMO_FREQS_HZ = (1.0, 2.0, 3.0, 10.0)
#: The files the demo writes, in the order it writes them.
DEMO_FILES = ("sweep.h5", "model.json", "fit.png", "design.json", "verify.json", "errors.png", "dualdob_coeffs.h",
              "rejection.png", "report.html")
_N_STAGES = 7


@dataclass
class DemoRun:
    """What the demo made.

    Attributes
    ----------
    platform : Platform
    seed : int
    band_hz : (float, float)
        Tuning band [Hz].
    sweep : SweepFile
    ident : IdentifyResult
    tuned : TuneOutcome
    verified, verified_paper : VerifyResult (and None without a paper design)
    export : FirmwareExport
    files : list of Path
        Every file written.
    stage_s : dict of str to float
        Wall time of each stage [s].
    wall_s : float
    """

    platform: Platform
    seed: int
    band_hz: tuple[float, float]
    sweep: Any = None
    ident: Any = None
    tuned: Any = None
    verified: Any = None
    verified_paper: Any = None
    export: Any = None
    files: list[Path] = field(default_factory=list)
    stage_s: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0


def improvement_db(platform: Platform, design: Any, freqs_hz: Any, band_hz: tuple[float, float],
                   n_band: int = 200) -> tuple[np.ndarray, float, float]:
    """``20 log10 |E_dual/E_0|`` [dB] of ``design`` on the platform's true plant at ``freqs_hz``, and
    its mean and maximum over ``n_band`` log-spaced frequencies of the band (the tuning metric;
    :func:`dualdob.app.bandfigures.band_figures`)."""
    b = band_figures(platform, design, band_hz, freqs_hz, n_band)
    return b.at_db, b.band_average_db, b.worst_db


def demo_forms(platform: Platform) -> tuple[str, str]:
    """The structures ``(ga_form, gp_form)`` the demo identifies on ``platform``.

    The paper's ``Ga~`` and the lag form of ``Gp~`` (which the tuner's ``Cfp`` family is built
    around) when the platform's true ``Ga`` is of the paper's form; else ``auto`` for both (a
    motor with a flexible load: its ``Ga`` has no zero at the origin, and its velocity loop
    is not the paper's second-order lag).

    Examples
    --------
    >>> from dualdob.platform import load_platform, reference_platform_path
    >>> demo_forms(load_platform()), demo_forms(load_platform(reference_platform_path().with_name("gimbal_platform.toml")))
    (('paper', 'lag2'), ('auto', 'auto'))
    """
    try:
        factor_ga(platform.Ga, strict=True)
    except ValueError:
        return "auto", "auto"
    return "paper", "lag2"


class _StageClock:
    """Times the demo's stages into ``run.stage_s`` and reports them to ``on_stage`` (start and end)."""

    def __init__(self, run: DemoRun, on_stage: Callable[[int, int, str, float | None], None] | None) -> None:
        self.run = run
        self.on_stage = on_stage
        self.count = 0

    @contextmanager
    def __call__(self, what: str) -> Iterator[None]:
        self.count += 1
        if self.on_stage:
            self.on_stage(self.count, _N_STAGES, what, None)
        try:
            with stage(_log, what) as st:
                yield
        finally:
            self.run.stage_s[what] = st.seconds       # a failed stage's time too (the log shows where it stopped)
        if self.on_stage:
            self.on_stage(self.count, _N_STAGES, what, st.seconds)


def _identify(run: DemoRun, out: Path, name: Callable[[str], str | None] | None) -> None:
    """Identify the simulated sweep, record where the model comes from, write ``model.json`` and ``fit.png``."""
    platform = run.platform
    ga_form, gp_form = demo_forms(platform)
    run.ident = api.identify(run.sweep, platform=platform, ga_form=ga_form, gp_form=gp_form)
    # the model records where it comes from (the report's "identified from" line)
    model = replace(run.ident.model, source=f"{out / 'sweep.h5'} (simulated on platform '{platform.name}', seed {run.seed})",
                    platform=platform_stamp(platform))
    run.ident = replace(run.ident, model=model)
    write_model(out / "model.json", model, name)
    plot_fit(out / "fit.png", run.ident.identification)
    run.files += [out / "model.json", out / "fit.png"]


def _verify(run: DemoRun, out: Path) -> None:
    """Verify the tuned design (and the paper's, when the platform has one); write ``verify.json`` and ``errors.png``."""
    platform = run.platform
    run.verified = api.verify(run.tuned.design, platform=platform, freqs_hz=DEMO_FREQS_HZ, amplitude=1e-2,
                              duration_s=20.0, seed=run.seed, keep_traces=True)
    if "paper" in platform.designs:
        run.verified_paper = api.verify("paper", platform=platform, freqs_hz=DEMO_FREQS_HZ, amplitude=1e-2,
                                        duration_s=20.0, seed=run.seed)
    write_json_atomic(out / "verify.json", run.verified.to_json())
    plot_errors(out / "errors.png", run.verified)
    run.files += [out / "verify.json", out / "errors.png"]


def _report(run: DemoRun, out: Path, name: Callable[[str], str | None] | None) -> None:
    """Write ``report.html`` of the run."""
    vset = {**run.verified.settings, "freqs_hz": list(DEMO_FREQS_HZ)}
    html = build_report(ReportInputs(platform=run.platform, model=run.ident.model, truth=run.sweep.truth,
                                     design=run.tuned.design, design_doc=run.tuned.document, verify_settings=vset,
                                     verified=run.verified), name=name)
    write_text_atomic(out / "report.html", html)
    run.files.append(out / "report.html")


def _output_folder(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DualdobInputError(f"-o {out_dir}: cannot create the folder ({exc.strerror}); choose another path") from None
    return out


def run_demo(platform: Platform, out_dir: str | Path, *, seed: int = 0, band_hz: tuple[float, float] = (1.0, 20.0),
             on_stage: Callable[[int, int, str, float | None], None] | None = None,
             name: Callable[[str], str | None] | None = None) -> DemoRun:
    """Run the pipeline into ``out_dir`` (created if missing) and return what it made.

    Parameters
    ----------
    platform : Platform
    out_dir : path-like
    seed : int
        Seed of the simulated sweep and of the verification runs.
    band_hz : (float, float)
        Tuning band [Hz].
    on_stage : callable, optional
        ``on_stage(i, n, what, seconds)``: called with ``seconds=None`` when stage ``i`` of ``n``
        starts and with its wall time [s] when it ends (the command's progress lines).
    name : callable, optional
        ``field -> flag``: how model.json and the report call the options their texts name (the
        command line passes its flags, :mod:`dualdob.cli.optionnames`); default: by the field.

    Returns
    -------
    DemoRun
    """

    out = _output_folder(out_dir)
    t0 = time.perf_counter()
    run = DemoRun(platform, seed, band_hz)
    clock = _StageClock(run, on_stage)
    (a0, a1), (v0, v1) = default_sweep_ranges_hz(platform)
    with clock(f"simulate the swept-sine experiments (acceleration {a0:g}-{a1:g} Hz, velocity {v0:g}-{v1:g} Hz)"):
        run.sweep = api.simulate_sweep(platform, seed=seed, path=out / "sweep.h5")
        run.files.append(out / "sweep.h5")
    with clock("identify Ga and Gp"):
        _identify(run, out, name)
    with clock(f"tune Cfa and Cfp over {band_hz[0]:g}-{band_hz[1]:g} Hz"):
        run.tuned = api.tune(run.ident.model, platform=platform, band_hz=band_hz, path=out / "design.json",
                             record={"band": f"{band_hz[0]:g}-{band_hz[1]:g}Hz"})
        run.files.append(out / "design.json")
    with clock("verify in the multi-rate time-domain simulation"):
        _verify(run, out)
    with clock("export the observers to a C header"):
        # the header `dualdob export` writes: the default target's realisation checked, every other
        # CMSIS array that fails its check left out and named (the tuner's goal is that target)
        run.export = api.export(run.tuned.design, platform=platform, path=out / "dualdob_coeffs.h")
        run.files.append(out / "dualdob_coeffs.h")
    with clock("rejection figure"):
        plot_rejection(out / "rejection.png", platform, shown_designs(platform, run.tuned.design), band_hz=band_hz,
                       title="Disturbance rejection, tuned vs paper")
        run.files.append(out / "rejection.png")
    with clock("HTML report"):
        _report(run, out, name)
    run.wall_s = time.perf_counter() - t0
    return run
