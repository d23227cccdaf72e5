"""The Python API: the pipeline as functions returning typed results.

Every model and compensator is also given as a python-control ``TransferFunction`` so a
notebook user can go on with ``control.bode_plot``, ``control.feedback`` and friends. The
commands of ``dualdob`` call these functions; this module sits above the domain packages
(``dualdob.sysid``, ``dualdob.tuning``, ``dualdob.sim``, ``dualdob.firmware``) and below the CLI.

Examples
--------
The whole pipeline (each function's own example is faster and checks its result):

>>> import dualdob.app.api as dd
>>> sweep = dd.simulate_sweep(seed=1)          # doctest: +SKIP
>>> ident = dd.identify(sweep)                 # doctest: +SKIP
>>> tuned = dd.tune(ident.model, band_hz=(1.0, 20.0))      # doctest: +SKIP
>>> table = dd.verify(tuned.design, freqs_hz=[1, 2, 3, 10])  # doctest: +SKIP
>>> header = dd.export(tuned.design).header_text             # doctest: +SKIP
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from dualdob.atomic import write_text_atomic
from dualdob.designdoc import DesignRecord
from dualdob.designfile import load_design, resolve_design, write_design
from dualdob.firmware import export_header
from dualdob.loops.algebra import LoopBlocks
from dualdob.modelfile import ModelFile
from dualdob.platform import Design, Platform, load_platform
from dualdob.sim import sweep_experiments
from dualdob.sim import verify as _verify
from dualdob.sim.stability import require_stable
from dualdob.stages import stage
from dualdob.sweepfile import SweepFile, read_sweep, write_sweep
from dualdob.sysid import identify as _identify
from dualdob.tuning import RunOptions, TuneSpec, design_document, paper_metrics, tune_compensators

__all__ = [
    "IdentifyResult",
    "TuneOutcome",
    "simulate_sweep",
    "identify",
    "tune",
    "analyze",
    "verify",
    "export",
    "transfer_functions",
]


def _platform(platform: Platform | str | Path | None) -> Platform:
    return platform if isinstance(platform, Platform) else load_platform(platform)


def _design(design: Design | str, platform: Platform) -> Design:
    return design if isinstance(design, Design) else resolve_design(str(design), platform)


def transfer_functions(design: Design | str, platform: Platform | str | None = None) -> dict[str, Any]:
    """python-control ``TransferFunction`` of every block of ``design`` on ``platform``.

    Parameters
    ----------
    design : Design or str
        A design, a design named in the platform file (``"paper"``) or a ``design.json`` path.
    platform : Platform or path, optional
        Default: the bundled reference platform.

    Returns
    -------
    dict of str to control.TransferFunction
        ``Ga`` (true plant) [rad/s^2 per V], ``Ga_model``, ``Gp_model``, ``Ca``, ``Cv``, ``Cp``,
        ``Cfa``, ``Cfp``.

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> tfs = dd.transfer_functions("paper")
    >>> sorted(tfs)
    ['Ca', 'Cfa', 'Cfp', 'Cp', 'Cv', 'Ga', 'Ga_model', 'Gp_model']
    >>> float(tfs["Ga"].dcgain())                    # the spring-restrained mirror: a double zero at s = 0
    0.0
    """
    p = _platform(platform)
    b = LoopBlocks.from_platform(p, _design(design, p))
    return {k: getattr(b, k).to_control() for k in ("Ga", "Ga_model", "Gp_model", "Ca", "Cv", "Cp", "Cfa", "Cfp")}


def simulate_sweep(platform: Platform | str | None = None, *, excitation: str = "stepped-sine", seed: int = 0,
                   noise: bool = True, path: str | Path | None = None, **options: Any) -> SweepFile:
    """Simulate the two swept-sine experiments (``dualdob simulate sweep``).

    Parameters
    ----------
    platform : Platform or path, optional
        Default: the bundled reference platform.
    excitation : {"stepped-sine", "chirp", "multisine"}
    seed : int
        Seed of every noise source.
    noise : bool
        Sensor noise on (default) or off.
    path : path-like, optional
        Also write the ``sweep.h5`` file (atomically).
    **options
        Passed to :func:`dualdob.sim.sweep_experiments` (ranges [Hz], amplitudes, steps, ``duration_s``).

    Returns
    -------
    SweepFile
        The two experiments (``.experiments["acceleration"]``, ``["velocity"]``) and ``.truth``.

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> sw = dd.simulate_sweep(excitation="chirp", duration_s=2.0, seed=1)
    >>> sorted(sw.experiments), sw.experiments["acceleration"].fs_hz
    (['acceleration', 'velocity'], 5000.0)
    >>> round(sw.truth["wn"], 2)                     # the simulated plant's natural frequency [rad/s]
    41.48
    """
    sw = sweep_experiments(_platform(platform), excitation=excitation, seed=seed, noise=noise, **options)
    if path is not None:
        write_sweep(path, sw)
    return sw


@dataclass(frozen=True)
class IdentifyResult:
    """Identified models.

    Attributes
    ----------
    model : ModelFile
        What ``model.json`` holds (write it with :func:`dualdob.modelfile.write_model`).
    identification : dualdob.sysid.Identification
        FRF estimates, warnings, the velocity cross-check, the truth check.
    Ga, Gp : control.TransferFunction or None
        ``Ga~`` [rad/s^2 per V] and ``Gp~`` [rad per rad/s] (without its dead time ``Gp_delay_s``).
    Gp_delay_s : float
        Dead time of ``Gp~`` [s].
    params : dict of str to float
        Fitted values of the ``Ga`` form (Ka, wn [rad/s], xi, Ta [s]).
    """

    model: ModelFile
    identification: Any
    Ga: Any
    Gp: Any
    Gp_delay_s: float
    params: Mapping[str, float] = field(default_factory=dict)


def identify(sweep: SweepFile | str | Path, *, platform: Platform | str | None = None, **options: Any) -> IdentifyResult:
    """Fit ``Ga~`` and ``Gp~`` in the paper's forms (``dualdob identify``).

    Parameters
    ----------
    sweep : SweepFile or path of a ``sweep.h5``
    platform : Platform or path, optional
        Supplies Ca and Cv for the velocity cross-check (default: the reference platform).
    **options
        Passed to :func:`dualdob.sysid.identify` (bands [Hz], ``fit_delay``, ...).

    Returns
    -------
    IdentifyResult

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> ident = dd.identify(dd.simulate_sweep(seed=1))           # the stepped sine of ``dualdob simulate sweep``
    >>> abs(ident.params["wn"] / 41.48 - 1) < 0.01   # within 1 % of the simulated plant's 41.48 rad/s
    True
    >>> ident.model.Gp is not None
    True
    """
    sw = sweep if isinstance(sweep, SweepFile) else read_sweep(sweep)
    res = _identify(sw, platform=_platform(platform), **options)
    m = res.model
    return IdentifyResult(
        model=m, identification=res,
        Ga=m.Ga.tf.to_control() if m.Ga is not None else None,
        Gp=m.Gp.tf.to_control() if m.Gp is not None else None,
        Gp_delay_s=m.Gp.delay_s if m.Gp is not None else 0.0,
        params={k: p.value for k, p in m.Ga.params.items()} if m.Ga is not None else {},
    )


@dataclass(frozen=True)
class TuneOutcome:
    """A tuned design.

    Attributes
    ----------
    design : Design
        Compensators and the observer models they were designed on.
    document : dict
        The ``design.json`` object (predicted rejection, constraints, solver report).
    Cfa, Cfp : control.TransferFunction
        The compensators as python-control objects (made on first access: python-control and
        the matplotlib it imports are a large import, recorded in
        ``bench/results/bench_imports.txt``, which ``dualdob tune`` does not need).
    band_average_db, worst_inband_db : float
        The metric: mean over 200 log-spaced in-band frequencies of 20 log10|E_dual/E_0|, and its maximum [dB].
    run : dualdob.tuning.TuneRun
        The tuner's own result (evaluation, solver report, stability) and the models used.
    platform : Platform
        The platform the design was tuned on.
    record : dualdob.designdoc.DesignRecord
        ``document`` as a typed record.
    """

    design: Design
    document: Mapping[str, Any]
    band_average_db: float
    worst_inband_db: float
    run: Any
    platform: Any = None
    record: DesignRecord | None = None

    @property
    def Cfa(self) -> Any:
        return self.design.Cfa.to_control()

    @property
    def Cfp(self) -> Any:
        return self.design.Cfp.to_control()


def tune(model: ModelFile | str | Path | None = None, *, platform: Platform | str | None = None,
         band_hz: tuple[float, float] = (1.0, 20.0), path: str | Path | None = None,
         options: RunOptions = RunOptions(), record: Mapping[str, Any] | None = None, **spec: Any) -> TuneOutcome:
    """Tune Cfa and Cfp (``dualdob tune``).

    Parameters
    ----------
    model : ModelFile, path of a model.json, "platform" or None
        Identified models; ``None``/``"platform"`` uses the platform's own models.
    platform : Platform or path, optional
        Default: the bundled reference platform.
    band_hz : (low, high)
        Design band [Hz].
    path : path-like, optional
        Also write ``design.json`` (atomically).
    options : RunOptions
        How the search runs: ``starts`` (local refinements, a count: reproducible results),
        ``budget_s`` (safety cap on its wall time [s]) and ``certificate`` (``"cone"``: one cone
        program whose duals certify the design, checked against the KKT multipliers; ``"kkt"``:
        the multipliers only, no cvxpy, faster; the design is the same).
    record : mapping, optional
        Extra entries for ``design.json``'s ``inputs.options`` (the CLI records the band as typed).
    **spec
        Fields of :class:`dualdob.tuning.TuneSpec` (family, order, constraint limits).

    Returns
    -------
    TuneOutcome

    Raises
    ------
    SpecificationError, ModelFileError, UnstableDesignError

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> from dualdob.tuning import RunOptions
    >>> tuned = dd.tune(band_hz=(1.0, 20.0), family="paper", options=RunOptions(starts=1))
    >>> tuned.band_average_db < -2.0                 # better than three loops over 1-20 Hz [dB]
    True
    >>> tuned.document["schema"], type(tuned.Cfa).__name__
    ('dualdob.design', 'TransferFunction')
    """
    log = logging.getLogger("dualdob.tune")
    p = _platform(platform)
    ts = TuneSpec(band_hz=(float(band_hz[0]), float(band_hz[1])), **spec)
    with stage(log, f"search: {ts.family} family, band {ts.band_hz[0]:g}-{ts.band_hz[1]:g} Hz, {options.starts} "
                    "start(s) (screening, multi-start SLSQP, certificate, stability check)") as st:
        run = tune_compensators(p, ts, str(model) if isinstance(model, Path) else model, options)
        st.note = f"models: {run.inputs.source}; band average {run.result.evaluation.cost_db:+.2f} dB"
    with stage(log, "paper's design on the same grids and constraints"):
        paper = paper_metrics(run, p)
    with stage(log, "design document (dense re-check on 20000 points, white-noise prediction)"):
        rec = design_document(run.result, run.ctx, run.inputs, p,
                              {**ts.to_dict(), **dict(record or {}), **options.to_dict()}, paper)
    if path is not None:
        with stage(log, f"write {path}"):
            write_design(path, rec)
            design = load_design(path)
    else:
        design = run.result.design
    ev = run.result.evaluation
    return TuneOutcome(design=design, document=rec.to_json(), band_average_db=float(ev.cost_db),
                       worst_inband_db=float(ev.worst_inband_db), run=run, platform=p, record=rec)


def analyze(design: Design | str = "paper", *, platform: Platform | str | None = None,
            freqs_hz: Sequence[float] = (1.0, 2.0, 3.0, 10.0)) -> Any:
    """Exact frequency-domain analysis (``dualdob analyze``).

    Parameters
    ----------
    design : Design or str
        A design, a name in the platform file (``"paper"``) or a ``design.json`` path.
    platform : Platform or path, optional
    freqs_hz : sequence of float
        Frequencies of the tabulated rejection [Hz].

    Returns
    -------
    dualdob.loops.analysis.Analysis
        Rejection, small-gain ratios, ``max |1 - Ga~ Cfa|``, stability (continuous and
        multi-rate) and margins.

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> an = dd.analyze("paper", freqs_hz=[1, 10])
    >>> bool(an.stability.stable), bool(an.multirate.stable)
    (True, True)
    >>> round(float(an.acc_dob_max), 3)              # the paper's |1 - Ga~ Cfa| peak (README errata)
    1.522
    """
    # the analysis is heavy (HEAVY_IMPORTS: python-control, and with it matplotlib; bench/results/bench_imports.txt),
    # and the other calls here (tune above all) do not need it
    from dualdob.loops.analysis import analyze as _analyze

    p = _platform(platform)
    return _analyze(p, _design(design, p), list(freqs_hz))


def verify(design: Design | str = "paper", *, platform: Platform | str | None = None,
           freqs_hz: Sequence[float] = (1.0, 2.0, 3.0, 10.0), amplitude: float = 1e-2, duration_s: float = 20.0,
           seed: int = 0, noise: bool = True, discrete: Any = None, keep_traces: bool = False,
           saturation: bool = False, quantization: bool = False, progress: Any = None) -> Any:
    """Time-domain disturbance test (``dualdob verify``).

    Parameters
    ----------
    design : Design or str
    platform : Platform or path, optional
    freqs_hz : sequence of float
        Disturbance frequencies [Hz].
    amplitude : float
        Base disturbance amplitude [rad].
    duration_s : float
        Simulated time per run [s]; the first half is discarded as transient.
    seed : int
        Noise seed.
    noise : bool
    discrete : dualdob.discretize.DiscreteDesign, optional
        Run these discrete (e.g. quantised) filters instead of the f64 discretisation.
    keep_traces : bool
        Keep the error traces (for :func:`dualdob.sim.plots.errors_figure`).
    saturation, quantization : bool
        Clip ``u`` at the platform's ``saturation_v``; apply its DAC/ADC bits.
    progress : callable, optional
        ``progress(steps)`` as the simulation advances.

    Returns
    -------
    dualdob.sim.VerifyResult
        ``.rows[i].rms`` / ``.peak`` [rad] per structure (``no_dob``, ``acc_dob``, ``dual_dob``).

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> res = dd.verify("paper", freqs_hz=[10.0], duration_s=2.0, noise=False)
    >>> r = res.rows[0]
    >>> r.rms["dual_dob"] < r.rms["no_dob"]          # the observers reject a 10 Hz base motion
    True
    """
    p = _platform(platform)
    return _verify(p, _design(design, p), list(freqs_hz), amplitude=amplitude, duration_s=duration_s, seed=seed,
                   noise=noise, discrete=discrete, keep_traces=keep_traces, saturation=saturation,
                   quantization=quantization, progress=progress)


def export(design: Design | str = "paper", *, platform: Platform | str | None = None,
           formats: Sequence[str] = ("f32", "q31"), prefix: str = "DUALDOB", include_controllers: bool = False,
           path: str | Path | None = None, on_inexact: str = "refuse", target: str = "delta-f32") -> Any:
    """Firmware export (``dualdob export --target c``).

    Parameters
    ----------
    design : Design or str
    platform : Platform or path, optional
    formats : sequence of {"f64", "f32", "q31", "q15"}
        CMSIS coefficient arrays written beside the f64 SOS and the ``_REF`` arrays (each where it
        passes its check).
    prefix : str
        C identifier prefix.
    include_controllers : bool
        Also export Ca, Cv, Cp.
    path : path-like, optional
        Also write the header (atomically).
    on_inexact : {"refuse", "warn"}
        A realisation measured above its refusal bound raises (``"refuse"``) or is written with a
        warning (``"warn"``, like ``dualdob export --allow-inexact``).
    target : str
        The firmware target (``dualdob export --firmware-format``, :mod:`dualdob.firmware.targets`).

    Returns
    -------
    dualdob.firmware.FirmwareExport
        ``.header_text``, ``.filters`` (one per discretised filter) and ``.warnings`` (the
        export's :class:`~dualdob.errors.DualdobWarning` messages, recorded there rather than
        raised to the caller).

    Raises
    ------
    UnstableDesignError
        The design's multi-rate loop on ``platform`` is unstable (the check of ``verify``,
        :func:`dualdob.sim.stability.require_stable`).

    Examples
    --------
    >>> import dualdob.app.api as dd
    >>> exp = dd.export("paper")
    >>> [f.key for f in exp.filters]
    ['CFA', 'CFA_GA', 'CFP', 'CFP_GP']
    >>> "DUALDOB_CFA_SOS" in exp.header_text
    True
    """
    p = _platform(platform)
    d = _design(design, p)
    require_stable(p, d)
    exp = export_header(p, d, formats=tuple(formats), prefix=prefix,
                        include_controllers=include_controllers, on_inexact=on_inexact, target=target)
    if path is not None:
        write_text_atomic(path, exp.header_text)
    return exp
