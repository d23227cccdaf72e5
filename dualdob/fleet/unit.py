"""One unit of a fleet: identify -> tune -> verify (optional) -> export, as a pure function.

:func:`run_unit` is what a Dask worker runs. It takes a :class:`UnitTask` holding the bytes of
the unit's sweep file and of the platform file (so a remote worker needs no shared file
system) and returns a :class:`UnitOutcome`: the texts of the unit's output files and its
record. It never raises for a unit's own problem: a bad file or a failed fit becomes
``status = "failed"`` with a one-line reason naming the stage. The client writes the files.

Determinism: the identification and the tuner are deterministic (the tuner's search is a
count of starts, not a time budget, unless the budget cap is reached), the verification is
seeded, and BLAS runs one thread per worker (threadpoolctl).
"""

from __future__ import annotations

import json
import os
import resource
import tempfile
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from threadpoolctl import threadpool_limits

from dualdob.designdoc import Compensator
from dualdob.errors import DualdobInputError, SweepFileError, reworded
from dualdob.modelfile import ModelFile, platform_stamp, write_model
from dualdob.platform import Platform, load_platform
from dualdob.sweepfile import SweepFile, read_sweep

from .app import api
from .record import (
    UNIT_SCHEMA,
    Covariance,
    LoopMargins,
    ParamEstimate,
    RejectionCurve,
    TruthCheck,
    UnitAnalysis,
    UnitIdentification,
    UnitOptions,
    UnitRecord,
    UnitTuned,
    UnitVerification,
    UnitWorker,
)

__all__ = ["UnitTask", "UnitOutcome", "run_unit", "UNIT_SCHEMA", "CURVE_FREQS_HZ", "OUTPUT_FILES"]

#: Frequencies of each unit's rejection curve in its record [Hz].
CURVE_FREQS_HZ = tuple(float(f) for f in np.geomspace(0.1, 500.0, 80))
#: Output files of a passed unit (identify-only runs write the first).
OUTPUT_FILES = ("model.json", "design.json", "dualdob_coeffs.h", "verify.json")


@dataclass(frozen=True)
class UnitTask:
    """What a worker needs for one unit.

    Attributes
    ----------
    name : str
    sweep_name : str
        File name of the sweep (kept in messages).
    sweep_source : str
        Path of the sweep on the client (replaces the worker's temporary path in messages).
    sweep_bytes, platform_bytes : bytes
        The sweep file and the platform TOML (``b""``: the bundled reference platform).
    platform_name : str
    options : UnitOptions
        The lot's options (the tune's :class:`dualdob.tuning.RunOptions` among them).
    input_hash : str
    option_names : callable, optional
        ``option_names(stage)`` gives the ``field -> flag`` naming of the single-unit command that
        runs that stage (:func:`dualdob.cli.optionnames.fleet_stage_names`): the CLI passes it so
        that a unit's reason names the options a user reruns the unit with; the API leaves the
        fields (module :mod:`dualdob.cli.optionnames`).
    """

    name: str
    sweep_name: str
    sweep_source: str
    sweep_bytes: bytes
    platform_bytes: bytes
    platform_name: str
    options: UnitOptions
    input_hash: str
    option_names: Callable[[str], Callable[[str], str | None]] | None = None


@dataclass
class UnitOutcome:
    """A unit's result: ``files`` (name -> text) to write, and the ``record`` (``unit.json``)."""

    name: str
    status: str
    reason: str
    files: dict[str, str] = field(default_factory=dict)
    record: UnitRecord = field(default_factory=UnitRecord)


def _one_line(exc: BaseException, tmp: str, source_dir: str,
              name: Callable[[str], str | None] | None = None) -> str:
    text = exc.render(name) if name is not None and isinstance(exc, DualdobInputError) else str(exc)
    msg = " ".join(text.split()) or type(exc).__name__
    msg = msg.replace(tmp + os.sep, source_dir + os.sep if source_dir else "").replace(tmp, source_dir or ".")

    return msg if isinstance(exc, DualdobInputError) else f"{type(exc).__name__}: {msg}"


def _param_record(fm: Any) -> dict[str, ParamEstimate]:
    return {k: ParamEstimate(float(p.value), p.unit, None if p.ci95 is None else [float(p.ci95[0]), float(p.ci95[1])])
            for k, p in fm.params.items()}


def _db(x: Any) -> list[float]:
    return [float(v) for v in 20 * np.log10(np.abs(np.asarray(x)))]


class _Stages:
    """The stage a unit is in (named in its failure) and the wall time of each finished one."""

    def __init__(self, timings: dict[str, float]) -> None:
        self.name = "read"
        self.timings = timings

    @contextmanager
    def timed(self, key: str, stage: str | None = None) -> Iterator[None]:
        """Run the body as stage ``stage`` (unchanged if None); its time [s] goes to ``timings[key]`` when it ends."""
        if stage is not None:
            self.name = stage
        t0 = time.perf_counter()
        yield
        self.timings[key] = time.perf_counter() - t0


def _read_inputs(task: UnitTask, tmp: Path) -> tuple[Platform, SweepFile]:
    """The unit's platform and sweep, from the task's bytes (written to ``tmp`` and read by the loaders)."""
    if task.platform_bytes:
        pp = tmp / (Path(task.platform_name).name or "platform.toml")
        pp.write_bytes(task.platform_bytes)
        platform = load_platform(pp)
    else:
        platform = load_platform(None)
    sp = tmp / task.sweep_name
    sp.write_bytes(task.sweep_bytes)
    sweep = read_sweep(sp)
    if "acceleration" not in sweep.experiments or "velocity" not in sweep.experiments:
        raise SweepFileError(f"{sp}: needs both experiments (/acceleration and /velocity) for a unit; "
                             f"has {', '.join(sweep.experiments)}")
    return platform, sweep


def _identify(task: UnitTask, tmp: Path, platform: Platform, sweep: SweepFile, out: UnitOutcome) -> ModelFile:
    """Identify the unit: ``model.json`` into ``out.files``, the parameters into the record."""
    ident = api.identify(sweep, platform=platform, gp_form=task.options.gp_form)
    model = replace(ident.model, platform={**platform_stamp(platform), "file": task.platform_name or "bundled"})
    mp = tmp / "model.json"
    # the unit's files read as `dualdob identify` writes them (with its flags) when the CLI runs the lot
    names = task.option_names("identify") if task.option_names is not None else None
    write_model(mp, model, names)
    out.files["model.json"] = mp.read_text(encoding="utf-8")
    ga = model.Ga
    out.record.identified = UnitIdentification(
        Ga=_param_record(ga),
        covariance=None if ga.covariance is None else Covariance(list(ga.covariance_params),
                                                                 np.asarray(ga.covariance).tolist()),
        Gp=_param_record(model.Gp) if model.Gp is not None else None,
        warnings=list(ident.identification.warnings) if names is None else reworded(list(ident.identification.warnings), names),
        truth_check={k: TruthCheck.from_json(v, f"truth_check.{k}") for k, v in ident.identification.truth_check.items()})
    return model


def _tune(task: UnitTask, tmp: Path, platform: Platform, model: ModelFile, out: UnitOutcome) -> Any:
    """Tune the unit's observers: ``design.json`` into ``out.files``, the design's figures into the record."""
    dp = tmp / "design.json"
    tuned = api.tune(model, platform=platform, band_hz=tuple(task.options.band_hz), path=dp, options=task.options.run)
    out.files["design.json"] = dp.read_text(encoding="utf-8")
    dr, noise = tuned.record, tuned.record.predicted_noise
    out.record.tuned = UnitTuned(
        band_average_db=float(tuned.band_average_db), worst_inband_db=float(tuned.worst_inband_db),
        predicted_rejection=dr.predicted_rejection,
        noise_rms_urad=noise.tuned.rms_urad, noise_three_loops_urad=noise.three_loops.rms_urad,
        noise_increase_db=noise.increase_db, active_constraints=[a.constraint for a in dr.active_constraints],
        disk_margins=dr.disk_margins,
        design={"Cfa": Compensator(dr.Cfa.num, dr.Cfa.den), "Cfp": Compensator(dr.Cfp.num, dr.Cfp.den)})
    return tuned


def _analysis(design: Any, plant: Platform) -> UnitAnalysis:
    """The record's analysis of the tuned design on the unit's plant: stability, margins, improvement curve."""
    an = api.analyze(design, platform=plant, freqs_hz=[f for f in CURVE_FREQS_HZ if f < plant.rates.nyquist_hz])
    r = an.response
    return UnitAnalysis(stable=bool(an.stability.stable and an.multirate.stable),
                        spectral_radius=float(an.multirate.spectral_radius),
                        margins={k: LoopMargins.from_json(v.to_dict(), f"margins.{k}") for k, v in an.margins.items()},
                        curve=RejectionCurve(freq_hz=[float(f) for f in an.freqs_hz],
                                             improvement_dual_db=[a - b for a, b in zip(_db(r.Edual), _db(r.E0))],
                                             E0_db=_db(r.E0)))


def _verify(design: Any, plant: Platform, opts: UnitOptions, out: UnitOutcome) -> None:
    """Verify the design in the time domain: ``verify.json`` into ``out.files``, the RMS per structure into the record."""
    v = api.verify(design, platform=plant, freqs_hz=list(opts.verify_freqs_hz),
                   duration_s=float(opts.verify_duration_s), seed=int(opts.seed))
    vj = v.to_json()
    out.files["verify.json"] = json.dumps(vj, indent=2, default=float) + "\n"
    rows = vj["rows"]   # verify.json's own layout (dualdob.app.api.verify), not a unit record
    out.record.verify = UnitVerification(
        freq_hz=[row["freq_hz"] for row in rows],
        rms_urad={s: [1e6 * row["rms"][s] for row in rows] for s in rows[0]["rms"]} if rows else {})


def _run_stages(task: UnitTask, tmp: Path, out: UnitOutcome, stages: _Stages) -> None:
    """Read, identify and (unless ``identify_only``) tune, analyse, verify (if asked) and export the unit."""
    with stages.timed("identify"):
        platform, sweep = _read_inputs(task, tmp)
        stages.name = "identify"
        model = _identify(task, tmp, platform, sweep, out)
    opts = task.options
    if opts.identify_only:
        return
    with stages.timed("tune", "tune"):
        tuned = _tune(task, tmp, platform, model, out)
    with stages.timed("analyze", "analyze"):
        plant = tuned.run.inputs.platform
        out.record.analysis = _analysis(tuned.design, plant)
    if opts.verify:
        with stages.timed("verify", "verify"):
            _verify(tuned.design, plant, opts, out)
    with stages.timed("export", "export"):
        exp = api.export(tuned.design, platform=platform, formats=tuple(opts.formats))
        out.files["dualdob_coeffs.h"] = exp.header_text


def run_unit(task: UnitTask) -> UnitOutcome:
    """Run one unit (module docstring). Never raises for the unit's own data or fit."""

    t_start = time.perf_counter()
    rec = UnitRecord(unit=task.name, source=task.sweep_source, input_hash=task.input_hash, options=task.options)
    out = UnitOutcome(task.name, "failed", "", {}, rec)
    stages = _Stages(rec.timings_s)
    with tempfile.TemporaryDirectory(prefix="dualdob-fleet-") as tmp, threadpool_limits(1):
        src_dir = str(Path(task.sweep_source).parent)
        try:
            _run_stages(task, Path(tmp), out, stages)
            out.status, out.reason = "passed", ""
        except Exception as exc:  # the unit fails with its reason; the lot goes on
            out.status = "failed"
            name = task.option_names(stages.name) if task.option_names is not None else None
            out.reason = f"{stages.name}: {_one_line(exc, tmp, src_dir, name)}"[:400]
    rec.status, rec.reason, rec.stage = out.status, out.reason, stages.name if out.status == "failed" else "done"
    rec.timings_s["total"] = time.perf_counter() - t_start
    rec.worker = UnitWorker(os.getpid(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    return out
