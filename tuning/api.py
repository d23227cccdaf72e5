"""One call from a platform and a specification to a checked design (what the CLI runs)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dualdob.errors import SpecificationError
from dualdob.modelfile import ModelFile
from dualdob.platform import Platform

from .designio import ModelInputs, resolve_models
from .families import PaperFamily, make_family
from .loops import LoopBlocks
from .optimize import TuneResult, tune
from .problem import TuneContext, TuneSpec, evaluate

__all__ = ["TuneRun", "tune_platform", "paper_metrics"]


@dataclass
class TuneRun:
    """A finished tuning run: the result, its context and the models used."""

    result: TuneResult
    ctx: TuneContext
    inputs: ModelInputs


def _context(inputs: ModelInputs, spec: TuneSpec) -> TuneContext:
    p = inputs.platform
    blocks = LoopBlocks.from_platform(p, None).with_(model_delay_s=inputs.model_delay_s)
    try:
        fam = make_family(spec.family, p.Ga_model, spec.order, spec.coef_bound)
    except ValueError as exc:
        raise SpecificationError(f"--family: {exc}") from None
    ng = None
    if np.isfinite(spec.max_noise_increase_db):
        from .noise import noise_grid

        ng = noise_grid(p, n=160)    # 0.04 % from the 4000-point budget on the reference
    return TuneContext.build(blocks, spec, fam, p.rates.fast_hz / 2, frf_freq_hz=inputs.frf_freq_hz, frf_H=inputs.frf_H,
                              ccd_hz=p.rates.ccd_hz, noise_grid=ng)


def tune_platform(platform: Platform, spec: TuneSpec, model: str | ModelFile | None = None, *,
                  budget_s: float = 60.0, max_inner: int | None = 4, check: Any = None) -> TuneRun:
    """Tune the dual-DOB compensators of ``platform`` for ``spec``.

    Parameters
    ----------
    platform : Platform
        Controllers, rates and delays (and, with ``model=None``/``"platform"``, the models).
    spec : TuneSpec
    model : str, ModelFile or None
        ``model.json`` path, a loaded :class:`ModelFile`, or ``None``/``"platform"``.
    budget_s : float
        Wall-clock budget of the multi-start local search [s] (no new start after it).
    max_inner : int, optional
        Cap on the number of local refinements (makes a run independent of machine load).
    check : callable, optional
        Stability check with the signature of :func:`dualdob.tuning.optimize.check_stability`
        default :func:`dualdob.tuning.optimize.check_stability`.

    Raises
    ------
    SpecificationError, ModelFileError, UnstableDesignError
    """
    spec.validate(platform)
    inputs = resolve_models(platform, model)
    ctx = _context(inputs, spec)
    starts = []
    if "paper" in platform.designs:
        # the platform's own design (in the paper family's coordinates) is one start of the local search
        try:
            d = platform.design("paper")
            th, x, y = PaperFamily(ctx.family.ga_model).from_paper(d.Cfa, d.Cfp)
            if np.all(np.isfinite([th.f_fa_hz, th.xi_fa, th.T2_s, *x, *y])) and th.T2_s > 0 and th.xi_fa > 0:
                starts.append(("platform design 'paper'", th, x, y))
        except (ValueError, IndexError, ZeroDivisionError):
            pass
    res = tune(ctx, platform=inputs.platform, budget_s=budget_s, max_inner=max_inner, starts_extra=starts, check=check,
               design_models={"Ga_model": inputs.platform.Ga_model, "Gp_model": inputs.platform.Gp_model,
                              "model_delay_s": inputs.model_delay_s})
    return TuneRun(res, ctx, inputs)


def paper_metrics(run: TuneRun, platform: Platform) -> dict[str, Any] | None:
    """The paper's design (platform ``[designs.paper]``) on the same grids and constraints."""
    if "paper" not in platform.designs:
        return None
    d = platform.design("paper")
    pf = PaperFamily(run.ctx.family.ga_model)
    try:
        th, x, y = pf.from_paper(d.Cfa, d.Cfp)
    except (ValueError, IndexError, ZeroDivisionError):
        return None
    sub = TuneContext(run.ctx.blocks, run.ctx.spec, pf, run.ctx.band, run.ctx.wide, run.ctx.frf, run.ctx.nyquist_hz,
                      run.ctx.frf_freq_hz, run.ctx.bounds, run.ctx.robust, run.ctx.noise)
    ev = evaluate(sub, th, x, y)
    return {"band_average_db": ev.cost_db, "worst_inband_db": ev.worst_inband_db,
            "worst_inband_freq_hz": ev.worst_inband_hz, "feasible_under_spec": ev.feasible,
            "violated": sorted(k for k, v in ev.values.items() if v.get("margin") is not None and v["margin"] < -1e-6),
            "improvement_vs_paper_db": float(ev.cost_db - run.result.evaluation.cost_db)
            if np.isfinite(ev.cost_db) else None}
