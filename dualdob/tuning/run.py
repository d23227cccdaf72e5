"""A tuning run: from a platform, its models and a specification to a certified, checked design.

:func:`tune_compensators` resolves the models, builds the tuning context (grids, goals,
family), runs :func:`dualdob.tuning.optimize.find_certified_design` and collects its warnings;
:func:`paper_metrics` puts the platform's own design on the same grids.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualdob.constraints import label_of
from dualdob.errors import DualdobWarning, OptionError, warning_text
from dualdob.loops.algebra import LoopBlocks
from dualdob.loops.jitter import jitter_grid
from dualdob.loops.noise import noise_grid
from dualdob.modelfile import ModelFile
from dualdob.platform import Platform

from .designio import ModelInputs, resolve_models
from .families import PaperFamily, make_family
from .optimize import TuneResult, find_certified_design
from .problem import TuneContext, TuneSpec, evaluate
from .runoptions import RunOptions
from .screen import Start

__all__ = ["TuneRun", "tune_compensators", "paper_metrics", "context", "context_for"]


@dataclass
class TuneRun:
    """A finished tuning run: the result, its context, the models used and the warnings raised.

    ``ctx`` is the context the design was certified on: the run's grids with the exchange
    points of :mod:`dualdob.tuning.exchange`.

    ``warnings`` holds the messages of the :class:`DualdobWarning` s raised while tuning (they
    are also re-emitted, so a caller's own filters see them).
    """

    result: TuneResult
    ctx: TuneContext
    inputs: ModelInputs
    warnings: list[str] = field(default_factory=list)


def context(inputs: ModelInputs, spec: TuneSpec) -> TuneContext:
    """The tuning context (grids, goals, family) of resolved model inputs and a specification."""
    p = inputs.platform
    blocks = LoopBlocks.from_platform(p, None).with_(model_delay_s=inputs.model_delay_s)
    try:
        fam = make_family(spec.family, p.Ga_model, spec.order, spec.coef_bound)
    except ValueError as exc:
        raise OptionError("family", str(exc)) from None
    ng = None
    if np.isfinite(spec.max_noise_increase_db):
        ng = noise_grid(p, n=160)    # docs/tuning.md: within 2e-4 dB of the 4000-point budget
    jg = None
    if spec.disturbance_psd is not None:
        jg = jitter_grid(p, spec.disturbance_psd)
    return TuneContext.build(blocks, spec, fam, p.rates.nyquist_hz, frf_freq_hz=inputs.frf_freq_hz, frf_H=inputs.frf_H,
                             ccd_hz=p.rates.ccd_hz, noise_grid=ng, jitter_grid=jg, confidence=inputs.confidence,
                             frf_var=inputs.frf_var)


def context_for(platform: Platform, spec: TuneSpec, model: str | ModelFile | None = None) -> TuneContext:
    """:func:`context` of ``platform`` (and ``model``, as :func:`tune_compensators` takes it).

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> ctx = context_for(load_platform(), TuneSpec())
    >>> len(ctx.band.w), ctx.family.name
    (200, 'fixed-order')
    """
    return context(resolve_models(platform, model), spec)


def tune_compensators(platform: Platform, spec: TuneSpec, model: str | ModelFile | None = None,
                      options: RunOptions = RunOptions(), *, check: Any = None) -> TuneRun:
    """Tune the dual-DOB compensators of ``platform`` for ``spec``.

    Parameters
    ----------
    platform : Platform
        Controllers, rates and delays (and, with ``model=None``/``"platform"``, the models).
    spec : TuneSpec
    model : str, ModelFile or None
        ``model.json`` path, a loaded :class:`ModelFile`, or ``None``/``"platform"``.
    options : RunOptions
        Starts, wall-clock budget, certificate and stage switches.
    check : callable, optional
        Stability check with the signature of :func:`dualdob.tuning.optimize.check_stability`
        (default: its multi-rate verdict).

    Raises
    ------
    SpecificationError, ModelFileError, UnstableDesignError

    Examples
    --------
    >>> from dualdob.platform import load_platform
    >>> run = tune_compensators(load_platform(), TuneSpec(family="paper"), options=RunOptions(starts=1))
    >>> run.result.evaluation.cost_db < -2.0, run.result.stability["stable"]
    (True, True)
    """
    spec.validate(platform)
    options.validate()
    inputs = resolve_models(platform, model)
    ctx = context(inputs, spec)
    starts = []
    if "paper" in platform.designs:
        # the platform's own design (in the paper family's coordinates) is one start of the local search
        try:
            d = platform.design("paper")
            th, x, y = PaperFamily(ctx.family.ga_model).from_paper(d.Cfa, d.Cfp)
            if np.all(np.isfinite([th.f_fa_hz, th.xi_fa, th.T2_s, *x, *y])) and th.T2_s > 0 and th.xi_fa > 0:
                starts.append(Start("platform design 'paper'", th, x, y))
        except (ValueError, IndexError, ZeroDivisionError):
            pass
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DualdobWarning)
        outside = inputs.band_outside_data(tuple(spec.band_hz))
        if outside:
            warnings.warn(outside, DualdobWarning, stacklevel=2)
        models = {"Ga_model": inputs.platform.Ga_model, "Gp_model": inputs.platform.Gp_model,
                  "model_delay_s": inputs.model_delay_s}
        res = find_certified_design(ctx, platform=inputs.platform, design_models=models, options=options,
                                    starts_extra=starts, check=check)
    msgs = []
    for w in caught:
        if issubclass(w.category, DualdobWarning):
            msgs.append(warning_text(w.message))
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return TuneRun(res, res.ctx if res.ctx is not None else ctx, inputs, msgs)


def paper_metrics(run: TuneRun, platform: Platform) -> dict[str, Any] | None:
    """The paper's design (platform ``[designs.paper]``) on the same grids and constraints
    (``violated``: the labels of the constraints it violates, sorted)."""
    if "paper" not in platform.designs:
        return None
    d = platform.design("paper")
    pf = PaperFamily(run.ctx.family.ga_model)
    try:
        th, x, y = pf.from_paper(d.Cfa, d.Cfp)
    except (ValueError, IndexError, ZeroDivisionError):
        return None
    ev = evaluate(run.ctx.with_family(pf), th, x, y)
    return {"band_average_db": ev.band_average_db, "worst_inband_db": ev.worst_inband_db,
            "worst_inband_freq_hz": ev.worst_inband_hz, "feasible_under_spec": ev.feasible,
            "violated": sorted(label_of(k) for k, v in ev.values.items()
                               if v.get("margin") is not None and v["margin"] < -1e-6),
            "improvement_vs_paper_db": float(ev.band_average_db - run.result.evaluation.band_average_db)
            if np.isfinite(ev.cost_db) else None}
