"""The Python API: the pipeline as functions returning typed results.

Every model and compensator is also given as a python-control ``TransferFunction`` so a
notebook user can go on with ``control.bode_plot``, ``control.feedback`` and friends.

Example
-------
>>> import dualdob.api as dd
>>> sweep = dd.simulate_sweep(seed=1)                      # or dualdob.sweepfile.read_sweep("sweep.h5")
>>> ident = dd.identify(sweep)
>>> ident.params["wn"]                                     # doctest: +SKIP
41.46...
>>> tuned = dd.tune(ident.model, band_hz=(1.0, 20.0))
>>> tuned.Cfa                                              # control.TransferFunction  # doctest: +SKIP
>>> table = dd.verify(tuned.design, freqs_hz=[1, 2, 3, 10])
>>> header = dd.export(tuned.design).header_text
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from .designfile import resolve_design
from .modelfile import ModelFile
from .platform import Design, Platform, load_platform
from .sweepfile import SweepFile, read_sweep, write_sweep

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


def transfer_functions(design: Design, platform: Platform | str | None = None) -> dict[str, Any]:
    """python-control ``TransferFunction`` of every block of ``design`` on ``platform``:
    ``Ga`` (true), ``Ga_model``, ``Gp_model``, ``Ca``, ``Cv``, ``Cp``, ``Cfa``, ``Cfp``."""
    from .tuning.loops import LoopBlocks

    b = LoopBlocks.from_platform(_platform(platform), design)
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
    path : path-like, optional
        Also write the ``sweep.h5`` file (atomically).
    **options
        Passed to :func:`dualdob.sim.sweep_experiments` (ranges [Hz], amplitudes, steps...).
    """
    from .sim import sweep_experiments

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
    """
    from .sysid import identify as _identify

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
    band_average_db, worst_inband_db : float
        The metric: mean over 200 log-spaced in-band frequencies of 20 log10|E_dual/E_0|, and its maximum [dB].
    run : dualdob.tuning.TuneRun
    """

    design: Design
    document: Mapping[str, Any]
    Cfa: Any
    Cfp: Any
    band_average_db: float
    worst_inband_db: float
    run: Any


def tune(model: ModelFile | str | Path | None = None, *, platform: Platform | str | None = None,
         band_hz: tuple[float, float] = (1.0, 20.0), path: str | Path | None = None, starts: int = 4,
         budget_s: float = 60.0, **spec: Any) -> TuneOutcome:
    """Tune Cfa and Cfp (``dualdob tune``).

    Parameters
    ----------
    model : ModelFile, path of a model.json, "platform" or None
        Identified models; ``None``/``"platform"`` uses the platform's own models.
    band_hz : (low, high)
        Design band [Hz].
    path : path-like, optional
        Also write ``design.json`` (atomically).
    starts : int
        Local refinements of the multi-start search (a count: reproducible results).
    budget_s : float
        Safety cap on the search's wall time [s].
    **spec
        Fields of :class:`dualdob.tuning.TuneSpec` (family, order, constraint limits).
    """
    from .designfile import load_design, write_design
    from .tuning import TuneSpec, design_document, paper_metrics, tune_platform

    p = _platform(platform)
    ts = TuneSpec(band_hz=tuple(band_hz), **spec)
    run = tune_platform(p, ts, str(model) if isinstance(model, Path) else model, budget_s=budget_s, max_inner=starts)
    doc = design_document(run.result, run.ctx, run.inputs, p, {**ts.to_dict(), "starts": starts, "budget_s": budget_s},
                          paper_metrics(run, p))
    if path is not None:
        write_design(path, doc)
        design = load_design(path)
    else:
        design = run.result.design
    ev = run.result.evaluation
    return TuneOutcome(design=design, document=doc, Cfa=design.Cfa.to_control(), Cfp=design.Cfp.to_control(),
                       band_average_db=float(ev.cost_db), worst_inband_db=float(ev.worst_inband_db), run=run)


def analyze(design: Design | str = "paper", *, platform: Platform | str | None = None,
            freqs_hz: Sequence[float] = (1.0, 2.0, 3.0, 10.0)) -> Any:
    """Exact frequency-domain analysis (``dualdob analyze``): a :class:`dualdob.tuning.analysis.Analysis`."""
    from .tuning.analysis import analyze as _analyze

    p = _platform(platform)
    return _analyze(p, _design(design, p), list(freqs_hz))


def verify(design: Design | str = "paper", *, platform: Platform | str | None = None,
           freqs_hz: Sequence[float] = (1.0, 2.0, 3.0, 10.0), amplitude: float = 1e-2, duration_s: float = 20.0,
           seed: int = 0, noise: bool = True, discrete: Any = None) -> Any:
    """Time-domain disturbance test (``dualdob verify``): a :class:`dualdob.sim.VerifyResult`."""
    from .sim import verify as _verify

    p = _platform(platform)
    return _verify(p, _design(design, p), list(freqs_hz), amplitude=amplitude, duration_s=duration_s, seed=seed,
                   noise=noise, discrete=discrete)


def export(design: Design | str = "paper", *, platform: Platform | str | None = None,
           formats: Sequence[str] = ("f32", "q31"), prefix: str = "DUALDOB", include_controllers: bool = False,
           path: str | Path | None = None, on_inexact: str = "refuse") -> Any:
    """Firmware export (``dualdob export``): a :class:`dualdob.firmware.FirmwareExport` with ``header_text``.

    ``on_inexact="warn"`` writes the header even when a realisation is above its refusal bound
    (the lines are in ``.warnings``), like ``dualdob export --allow-inexact``.
    """
    from .atomic import write_text_atomic
    from .firmware import export_header

    p = _platform(platform)
    exp = export_header(p, _design(design, p), formats=tuple(formats), prefix=prefix,
                        include_controllers=include_controllers, on_inexact=on_inexact)
    if path is not None:
        write_text_atomic(path, exp.header_text)
    return exp
