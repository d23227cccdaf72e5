"""A fleet unit's record (``<unit>/unit.json``) as typed records with ``to_json`` / ``from_json``.

:class:`UnitRecord` holds what one unit did: its options (:class:`UnitOptions`, the tune's
:class:`dualdob.tuning.RunOptions` inside), the identified parameters
(:class:`UnitIdentification`), the design's figures (:class:`UnitTuned`), the analysis of the
design on the unit's plant (:class:`UnitAnalysis`), the time-domain verification
(:class:`UnitVerification`), the status and the reason of a failure. The worker builds it, the
client writes it, the summary and the shared design read its attributes.

``from_json(obj).to_json() == obj`` for every ``unit.json`` (schema ``dualdob.fleet-unit`` v1),
key order included: each part keeps the keys it was read with (:class:`dualdob.designdoc.JsonRecord`),
so an older file that lacks a key loads (the field keeps its default) and is written back
without it. Built in code, a record leaves out the parts a unit did not reach (a unit that
failed in identification has no ``tuned``).

Examples
--------
>>> rec = UnitRecord(unit="unit-0000", status="failed", reason="read: not a sweep file", stage="read")
>>> [k for k in rec.to_json()][:4], "identified" in rec.to_json()
(['schema', 'version', 'unit', 'source'], False)
>>> UnitRecord.from_json(rec.to_json()).to_json() == rec.to_json()
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

from dualdob.designdoc import Compensator, DiskMargins, JsonRecord, PredictedRejection
from dualdob.errors import DesignFileError
from dualdob.tuning.runoptions import RunOptions

__all__ = ["UNIT_SCHEMA", "UnitOptions", "ParamEstimate", "Covariance", "TruthCheck", "UnitIdentification", "UnitTuned",
           "LoopMargins", "RejectionCurve", "UnitAnalysis", "UnitVerification", "UnitWorker", "UnitRecord"]

UNIT_SCHEMA = "dualdob.fleet-unit"


@dataclass(frozen=True)
class UnitOptions:
    """The options every unit of a lot runs with (``unit.json`` ``options``; part of the input hash).

    Attributes
    ----------
    band_hz : tuple of float
        Design band of the tune [Hz].
    run : dualdob.tuning.RunOptions
        How the tune runs (``starts``, ``budget_s`` [s] in the file).
    verify : bool
        Run the time-domain verification.
    verify_freqs_hz : tuple of float
        Verification frequencies [Hz].
    verify_duration_s : float
        Verification run length per frequency [s].
    formats : tuple of str
        Header formats (f32, q31, q15).
    gp_form : str
        Form of ``Gp~`` (lag2, resonant, auto).
    identify_only : bool
        Identify only: no tune, analysis, verification or export.
    seed : int
        Seed of the verification's noise.
    extra : dict
        Keys of the file these options do not name (a newer writer's), written back as read.
    keys : tuple of str or None
        Keys of the JSON object it was read from, in their order (None: built in code, all keys).
    """

    band_hz: tuple[float, float] = (1.0, 20.0)
    run: RunOptions = field(default_factory=RunOptions)
    verify: bool = False
    verify_freqs_hz: tuple[float, ...] = (1.0, 2.0, 3.0, 10.0)
    verify_duration_s: float = 20.0
    formats: tuple[str, ...] = ("f32", "q31")
    gp_form: str = "auto"
    identify_only: bool = False
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    keys: tuple[str, ...] | None = field(default=None, repr=False, compare=False)

    #: The file's keys in their order; ``starts`` and ``budget_s`` are the run options' own (RunOptions.to_dict).
    KEYS: ClassVar[tuple[str, ...]] = ("band_hz", "starts", "budget_s", "verify", "verify_freqs_hz",
                                       "verify_duration_s", "formats", "gp_form", "identify_only", "seed")

    def to_json(self) -> dict[str, Any]:
        """The ``options`` object of ``unit.json`` (the keys it was read with, in their order)."""
        run = self.run.to_dict()
        values = {"band_hz": list(self.band_hz), **run, "verify": self.verify,
                  "verify_freqs_hz": list(self.verify_freqs_hz), "verify_duration_s": self.verify_duration_s,
                  "formats": list(self.formats), "gp_form": self.gp_form, "identify_only": self.identify_only,
                  "seed": self.seed, **self.extra}
        keys = self.keys if self.keys is not None else [*self.KEYS, *(k for k in run if k not in self.KEYS),
                                                                  *self.extra]
        return {k: values[k] for k in keys if k in values}

    @classmethod
    def from_json(cls, obj: Any, where: str = "unit.json.options") -> UnitOptions:
        """The options of the JSON object ``obj``; a key it lacks keeps its default.

        Raises
        ------
        DesignFileError
            ``obj`` is not an object.
        """
        if not isinstance(obj, Mapping):
            raise DesignFileError(f"{where}: expected an object, got {type(obj).__name__}")
        d = cls()
        run = RunOptions(starts=obj.get("starts", d.run.starts), budget_s=obj.get("budget_s", d.run.budget_s),
                         force=bool(obj.get("force", False)))
        return cls(band_hz=tuple(obj.get("band_hz", d.band_hz)), run=run, verify=bool(obj.get("verify", d.verify)),
                   verify_freqs_hz=tuple(obj.get("verify_freqs_hz", d.verify_freqs_hz)),
                   verify_duration_s=obj.get("verify_duration_s", d.verify_duration_s),
                   formats=tuple(obj.get("formats", d.formats)), gp_form=obj.get("gp_form", d.gp_form),
                   identify_only=bool(obj.get("identify_only", d.identify_only)), seed=obj.get("seed", d.seed),
                   extra={k: v for k, v in obj.items() if k not in (*cls.KEYS, "force")}, keys=tuple(obj))


@dataclass
class ParamEstimate(JsonRecord):
    """A fitted parameter: its value (in ``unit``) and 95 % interval (None: fixed, or no covariance)."""

    value: float | None = None
    unit: str | None = None
    ci95: list[float] | None = None


@dataclass
class Covariance(JsonRecord):
    """Covariance of the fitted ``Ga`` parameters (``params`` name the rows, in their units squared)."""

    params: list[str] = field(default_factory=list)
    matrix: list[list[float]] = field(default_factory=list)


@dataclass
class TruthCheck(JsonRecord):
    """A fitted parameter against the sweep's truth: both values, ``estimate / truth - 1`` and whether the 95 %
    interval covers the truth."""

    truth: float | None = None
    estimate: float | None = None
    rel_error: float | None = None
    covered: bool | None = None


@dataclass
class UnitIdentification(JsonRecord):
    """The ``identified`` part: ``Ga`` and ``Gp`` parameters, ``Ga``'s covariance, the fit's warnings and its
    check against the sweep's truth (when the file carries one)."""

    Ga: dict[str, ParamEstimate] = field(default_factory=dict)
    covariance: Covariance | None = None
    Gp: dict[str, ParamEstimate] | None = None
    warnings: list[str] = field(default_factory=list)
    truth_check: dict[str, TruthCheck] = field(default_factory=dict)


@dataclass
class UnitTuned(JsonRecord):
    """The ``tuned`` part: what the fleet summary shows of the unit's design.json, in that file's records
    (:mod:`dualdob.designdoc`); band figures are 20 log10 |E_dual/E_0| [dB], noise RMS [urad]."""

    band_average_db: float | None = None
    worst_inband_db: float | None = None
    predicted_rejection: PredictedRejection | None = None
    noise_rms_urad: float | None = None
    noise_three_loops_urad: float | None = None
    noise_increase_db: float | None = None
    active_constraints: list[str] = field(default_factory=list)
    disk_margins: DiskMargins | None = None
    design: dict[str, Compensator] | None = None


@dataclass
class LoopMargins(JsonRecord):
    """Classical margins of one loop: gain [dB] and phase [deg], at their crossovers [Hz] (None: no crossing)."""

    gain_margin_db: float | None = None
    phase_crossover_hz: float | None = None
    phase_margin_deg: float | None = None
    gain_crossover_hz: float | None = None


@dataclass
class RejectionCurve(JsonRecord):
    """``20 log10 |E_dual/E_0|`` and ``20 log10 |E_0|`` [dB] at ``freq_hz`` [Hz]."""

    freq_hz: list[float] = field(default_factory=list)
    improvement_dual_db: list[float] = field(default_factory=list)
    E0_db: list[float] = field(default_factory=list)


@dataclass
class UnitAnalysis(JsonRecord):
    """The ``analysis`` part: the design on the unit's identified plant (stability, margins per loop, curve)."""

    stable: bool | None = None
    spectral_radius: float | None = None
    margins: dict[str, LoopMargins] = field(default_factory=dict)
    curve: RejectionCurve | None = None


@dataclass
class UnitVerification(JsonRecord):
    """The ``verify`` part: LOS RMS [urad] per structure (``dual_dob``, ...) at each frequency [Hz]."""

    freq_hz: list[float] = field(default_factory=list)
    rms_urad: dict[str, list[float]] = field(default_factory=dict)


@dataclass
class UnitWorker(JsonRecord):
    """The process that ran the unit and its peak resident memory [MB]."""

    pid: int | None = None
    peak_rss_mb: float | None = None


@dataclass
class UnitRecord(JsonRecord):
    """A unit's record (module docstring): ``status`` is ``passed`` or ``failed``, ``reason`` the failure in one
    line (``<stage>: ...``), ``stage`` where it failed (``done`` when it passed), ``timings_s`` the wall time of
    each stage [s], ``outputs`` the SHA-256 of each file written."""

    schema: str = UNIT_SCHEMA
    version: int = 1
    unit: str = ""
    source: str = ""
    input_hash: str = ""
    options: UnitOptions = field(default_factory=UnitOptions)
    timings_s: dict[str, float] = field(default_factory=dict)
    identified: UnitIdentification | None = None
    tuned: UnitTuned | None = None
    analysis: UnitAnalysis | None = None
    verify: UnitVerification | None = None
    status: str = "failed"
    reason: str = ""
    stage: str = ""
    worker: UnitWorker | None = None
    outputs: dict[str, str] | None = None

    #: Parts a unit has only when it reached them: left out of the JSON while None (when built in code).
    OPTIONAL: ClassVar[tuple[str, ...]] = ("identified", "tuned", "analysis", "verify", "worker", "outputs")

    @property
    def passed(self) -> bool:
        """Whether the unit passed every stage it was asked for."""
        return self.status == "passed"

    @classmethod
    def from_json(cls, obj: Any, where: str = "unit.json") -> UnitRecord:
        """The record of the JSON object ``obj`` (``where`` names it in errors).

        Raises
        ------
        DesignFileError
            A part of the wrong kind.
        """
        if not isinstance(obj, Mapping):
            raise DesignFileError(f"{where}: expected an object, got {type(obj).__name__}")
        opts = UnitOptions.from_json(obj.get("options", {}), f"{where}.options")
        rec = super().from_json({k: v for k, v in obj.items() if k != "options"}, where)
        rec.options, rec.keys = opts, tuple(obj)
        return rec

    def to_json(self) -> dict[str, Any]:
        """The JSON object: the keys it was read with, in their order; built in code, every part it has."""
        out = super().to_json()
        if "options" in out:
            out["options"] = self.options.to_json()
        if self.keys is None:
            for k in self.OPTIONAL:
                if out.get(k, 0) is None:
                    del out[k]
        return out
