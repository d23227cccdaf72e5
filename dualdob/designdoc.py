"""``design.json`` as a typed record: :class:`DesignRecord` with ``to_json`` / ``from_json``.

``dualdob tune`` writes the file from a :class:`DesignRecord`; the printout reads the record,
not the dict. ``from_json(doc).to_json() == doc`` for every file (schema ``dualdob.design``
v1): each section keeps its keys, in their order, including keys this module does not name
(kept in ``extra``) and keys an older file lacks (left out again). The ``constraints`` and
``dense_check`` sections are keyed by constraint label in the file and by constraint id in
the record (:mod:`dualdob.constraints` holds both).

Examples
--------
>>> doc = {"schema": "dualdob.design", "version": 1, "name": "d", "Cfa": {"num": [1.0], "den": [1.0]},
...        "constraints": {"peak |E_dual| [dB]": {"value": 2.0, "limit": 6.0, "margin": 4.0, "freq_hz": 30.0}}}
>>> rec = DesignRecord.from_json(doc)
>>> rec.constraints["peak"].margin, rec.objective is None
(4.0, True)
>>> rec.to_json() == doc
True
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Mapping, Union

from .constraints import by_label, label_of
from .errors import DesignFileError

__all__ = ["JsonRecord", "DesignRecord", "ConstraintValue", "PaperMetrics", "Objective", "NoiseBudget", "PredictedNoise",
           "DenseCheck", "ActiveConstraint", "BoundHit", "Optimality", "Stability", "ContinuousCheck",
           "DiskMarginPoint", "DiskMarginSet", "DiskMargins", "WorstInBand", "AccOnly", "CfaOff", "Fallback",
           "FirmwareCheck", "Firmware", "JitterBudget", "JitterPSD", "Jitter", "Inputs", "PredictedRejection",
           "Compensator", "PromiseCell", "Promise", "BREAK_POINTS"]


@dataclass
class JsonRecord:
    """A JSON object with named, typed fields; keys it does not name go to ``extra``."""

    extra: dict[str, Any] = field(default_factory=dict, repr=False, compare=False, kw_only=True)
    keys: tuple[str, ...] | None = field(default=None, repr=False, compare=False, kw_only=True)
    #: Fields whose JSON object (or list) is keyed by constraint label.
    BY_LABEL: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def _names(cls) -> list[str]:
        return [f.name for f in fields(cls) if f.name not in ("extra", "keys")]

    @classmethod
    def from_json(cls, obj: Any, where: str = "design.json") -> Any:
        """The record of the JSON object ``obj`` (``where`` names it in errors).

        Raises
        ------
        DesignFileError
            A section of the wrong kind (an object expected and something else found).
        """
        if not isinstance(obj, Mapping):
            raise DesignFileError(f"{where}: expected an object, got {type(obj).__name__}")
        hints = typing.get_type_hints(cls)
        names = set(cls._names())
        kw = {k: _parse(hints[k], v, f"{where}.{k}", k in cls.BY_LABEL) for k, v in obj.items() if k in names}
        return cls(**kw, extra={k: v for k, v in obj.items() if k not in names}, keys=tuple(obj))

    def has(self, name: str) -> bool:
        """Whether the object this record was read from had the key ``name`` (always, when built in code)."""
        return self.keys is None or name in self.keys

    def to_json(self) -> dict[str, Any]:
        """The JSON object: the keys it was read with, in their order (all fields when built in code)."""
        out: dict[str, Any] = {}
        for k in self.keys if self.keys is not None else [*self._names(), *self.extra]:
            if k in self.extra:
                out[k] = self.extra[k]
            else:
                out[k] = _dump(getattr(self, k), k in self.BY_LABEL)
        return out


def _parse(tp: Any, v: Any, where: str, labels: bool) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Union or origin is types.UnionType:
        if v is None:
            return None
        tp = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if isinstance(tp, type) and issubclass(tp, JsonRecord):
        return tp.from_json(v, where)
    if origin is dict and isinstance(args[1], type) and issubclass(args[1], JsonRecord):
        if not isinstance(v, Mapping):
            raise DesignFileError(f"{where}: expected an object, got {type(v).__name__}")
        return {(by_label(k).id if labels else k): args[1].from_json(x, f"{where}.{k}") for k, x in v.items()}
    if origin is list and isinstance(args[0], type) and issubclass(args[0], JsonRecord):
        if not isinstance(v, list):
            raise DesignFileError(f"{where}: expected a list, got {type(v).__name__}")
        return [args[0].from_json(x, f"{where}[{i}]") for i, x in enumerate(v)]
    if labels and isinstance(v, list):
        return [by_label(x).id for x in v]
    return v


def _dump(v: Any, labels: bool) -> Any:
    if isinstance(v, JsonRecord):
        return v.to_json()
    if isinstance(v, dict):
        return {(label_of(k) if labels else k): _dump(x, False) for k, x in v.items()}
    if isinstance(v, list):
        return [(label_of(x) if labels and isinstance(x, str) else _dump(x, False)) for x in v]
    return v


@dataclass
class ConstraintValue(JsonRecord):
    """The worst value of one constraint, its limit and margin (``limit - value``), where [Hz]."""

    value: float | None = None
    limit: float | None = None
    margin: float | None = None
    freq_hz: float | None = None


@dataclass
class PaperMetrics(JsonRecord):
    """The platform's paper design on the tuned design's grids and constraints."""

    band_average_db: float | None = None
    worst_inband_db: float | None = None
    worst_inband_freq_hz: float | None = None
    feasible_under_spec: bool | None = None
    violated: list[str] = field(default_factory=list)
    BY_LABEL: ClassVar[tuple[str, ...]] = ("violated",)


@dataclass
class Objective(JsonRecord):
    """The metric [dB]: band average and worst of ``20 log10 |E_dual/E_0|``, and what was minimised."""

    definition: str | None = None
    band_average_db: float | None = None
    worst_inband_db: float | None = None
    minimised: str | None = None
    minimised_db: float | None = None
    worst_inband_freq_hz: float | None = None
    paper_design: PaperMetrics | None = None


@dataclass
class NoiseBudget(JsonRecord):
    """White-noise LOS RMS of one design [urad], by source."""

    rms_urad: float | None = None
    by_source_urad: dict[str, float] | None = None


@dataclass
class PredictedNoise(JsonRecord):
    """Predicted white-noise LOS RMS of three loops, the tuned and the paper's design."""

    record_s: float | None = None
    three_loops: NoiseBudget | None = None
    tuned: NoiseBudget | None = None
    increase_db: float | None = None
    paper_design: NoiseBudget | None = None


@dataclass
class DenseCheck(JsonRecord):
    """Every constraint re-evaluated on ``points`` dense frequencies; ``exceeded``: ids beyond ``tolerance``
    (dB for a dB row, a fraction of the limit for a ratio row).

    The exchange loop of the tuner (:mod:`dualdob.tuning.exchange`) ran ``exchange_rounds``
    re-solves (at most ``exchange_round_limit``) and added ``exchange_points_hz`` to the grid;
    ``exchange_history`` is the worst excess over every row before the first round and after
    each, ``worst_before`` / ``worst_after`` the row it was on (``{constraint, value, limit,
    freq_hz, excess, unit}``), ``converged`` whether every row ends within ``tolerance``.
    ``forced``: a design beyond it, written because ``--force`` asked for it.
    """

    points: int | None = None
    values: dict[str, ConstraintValue] = field(default_factory=dict)
    exceeded: list[str] = field(default_factory=list)
    tolerance: float | None = None
    exchange_rounds: int | None = None
    exchange_round_limit: int | None = None
    exchange_points_hz: list[float] = field(default_factory=list)
    exchange_history: list[float] = field(default_factory=list)
    exchange_stopped: str | None = None
    converged: bool | None = None
    worst_before: dict[str, Any] | None = None
    worst_after: dict[str, Any] | None = None
    cost_change_db: float | None = None
    forced: bool | None = None
    BY_LABEL: ClassVar[tuple[str, ...]] = ("values", "exceeded")


@dataclass
class ActiveConstraint(JsonRecord):
    """A constraint active at the design (its label), where [Hz], its cone dual and KKT multiplier."""

    constraint: str = ""
    freq_hz: list[float] = field(default_factory=list)
    max_dual: float | None = None
    kkt_multiplier: float | None = None


@dataclass
class BoundHit(JsonRecord):
    """A search coordinate on its box: ``bound`` ``"lower"``/``"upper"``, the option that moves it."""

    coord: str = ""
    bound: str = ""
    value: float | None = None
    option: str | None = None


@dataclass
class Optimality(JsonRecord):
    """The first-order check of the returned point."""

    first_order_ok: bool | None = None
    at_bounds: list[BoundHit] = field(default_factory=list)


@dataclass
class ContinuousCheck(JsonRecord):
    """The continuous-time Pade check: stable, and the largest real part of a pole [rad/s]."""

    stable: bool | None = None
    max_real_part: float | None = None


@dataclass
class Stability(JsonRecord):
    """The nominal multi-rate loop's verdict (and the continuous Pade check when run)."""

    stable: bool | None = None
    spectral_radius: float | None = None
    n_states: int | None = None
    continuous: ContinuousCheck | None = None


@dataclass
class DiskMarginPoint(JsonRecord):
    """Balanced disk margin at one break point: ``alpha``, gain [dB] and phase [deg] margins, where [Hz]."""

    alpha: float | None = None
    gain_margin_db: float | None = None
    phase_margin_deg: float | None = None
    freq_hz: float | None = None


#: The loop-breaking points of the disk margins, in the order reports list them.
BREAK_POINTS = ("u", "r_a", "v")


@dataclass
class DiskMarginSet(JsonRecord):
    """Disk margins of one structure (or the goal) at the break points ``u``, ``r_a``, ``v``."""

    structure: str | None = None
    u: DiskMarginPoint | None = None
    r_a: DiskMarginPoint | None = None
    v: DiskMarginPoint | None = None

    def point(self, p: str) -> DiskMarginPoint:
        """The margins at ``p`` (an empty point, read from ``{}``, where the file has none)."""
        got = getattr(self, p, None) if p in BREAK_POINTS else None
        return got if got is not None else DiskMarginPoint(keys=())

    def points(self) -> list[str]:
        """The break points this set holds."""
        return [p for p in BREAK_POINTS if getattr(self, p) is not None]


@dataclass
class DiskMargins(JsonRecord):
    """Disk margins at u, r_a, v of three loops, the paper's and the tuned design, and the goal."""

    rule: str | None = None
    goal: DiskMarginSet | None = None
    design: DiskMarginSet | None = None
    three_loops: DiskMarginSet | None = None
    met: bool | None = None
    paper: DiskMarginSet | None = None


@dataclass
class WorstInBand(JsonRecord):
    """The worst in-band value [dB] and where [Hz]."""

    worst_db: float | None = None
    freq_hz: float | None = None


@dataclass
class AccOnly(JsonRecord):
    """The fallback with the position observer off: worst in-band ``20 log10 |E_acc/E_0|``."""

    limit_db: float | None = None
    design: WorstInBand | None = None
    paper: WorstInBand | None = None


@dataclass
class CfaOff(JsonRecord):
    """The fallback with the acceleration observer off: its stability."""

    stable: bool | None = None
    spectral_radius: float | None = None


@dataclass
class Fallback(JsonRecord):
    acc_only: AccOnly | None = None
    cfa_off: CfaOff | None = None


@dataclass
class FirmwareCheck(JsonRecord):
    """One realisation's measured error against its bound (of the output peak)."""

    filter: str = ""
    realisation: str = ""
    error: float | None = None
    bound: float | None = None
    refuse_above: float | None = None
    ok: bool | None = None


@dataclass
class Firmware(JsonRecord):
    format: str | None = None
    ok: bool | None = None
    checks: list[FirmwareCheck] = field(default_factory=list)


@dataclass
class JitterBudget(JsonRecord):
    """Predicted LOS jitter [urad RMS] of one design and its parts."""

    structure: str | None = None
    total_urad: float | None = None
    parts_urad: dict[str, float] = field(default_factory=dict)


@dataclass
class JitterPSD(JsonRecord):
    """The base-motion spectrum the jitter was predicted under: its file, quantity, range [Hz]."""

    source: str | None = None
    quantity: str | None = None
    range_hz: list[float] | None = None


@dataclass
class Jitter(JsonRecord):
    psd: JitterPSD | None = None
    objective: str | None = None
    budgets: dict[str, JitterBudget] = field(default_factory=dict)


@dataclass
class Inputs(JsonRecord):
    platform: str | None = None
    model: str | None = None
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def band_hz(self) -> tuple[float, float] | None:
        """The design band [Hz] the file records (None: not recorded)."""
        b = self.options.get("band_hz")
        return (float(b[0]), float(b[1])) if isinstance(b, (list, tuple)) and len(b) == 2 else None


@dataclass
class PredictedRejection(JsonRecord):
    """``E_0``, ``E_acc``, ``E_dual`` [dB] at a few frequencies, and ``E_dual - E_0``."""

    freq_hz: list[float] = field(default_factory=list)
    E0_db: list[float] = field(default_factory=list)
    Eacc_db: list[float] = field(default_factory=list)
    Edual_db: list[float] = field(default_factory=list)
    improvement_dual_db: list[float] = field(default_factory=list)


@dataclass
class Compensator(JsonRecord):
    """A compensator's coefficients (descending powers of s); its physical parameters in ``extra``."""

    num: list[float] = field(default_factory=list)
    den: list[float] = field(default_factory=list)

    def parameters(self) -> dict[str, float]:
        """Its physical parameters (the numbers design.json carries beside ``num`` and ``den``)."""
        return {k: v for k, v in self.extra.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


@dataclass
class PromiseCell(JsonRecord):
    """One constraint's worst value on one plant set: its value (the row's unit), where [Hz], and whether it holds.

    ``plant`` names the plant set (``model``: the nominal model on the tuning grid; ``dense``: the
    nominal model on the dense grid; ``measured``: the measured FRF lines of model.json;
    ``region``: the plants of the model's confidence region). ``share`` is, for a sampled set, the
    fraction of its plants on which the row holds (None for a single plant); ``n_plants`` their
    number. ``measured``: ``noise_sd`` is the standard deviation of the lines' noise's effect on
    the value at ``freq_hz`` (the row's unit), and ``holds`` means within the limit up to two of
    them at every line (:mod:`dualdob.tuning.promises`). ``dense``: ``n_points`` of its grid.
    ``region``: ``holds`` means a share of at least the region's confidence level.
    """

    plant: str = ""
    value: float | None = None
    freq_hz: float | None = None
    holds: bool | None = None
    share: float | None = None
    n_plants: int | None = None
    noise_sd: float | None = None
    n_points: int | None = None


@dataclass
class Promise(JsonRecord):
    """One constraint (by id) with its limit and its worst value on every plant set it was checked on."""

    constraint: str = ""
    label: str | None = None
    unit: str | None = None
    limit: float | None = None
    cells: list[PromiseCell] = field(default_factory=list)

    def on(self, plant: str) -> PromiseCell | None:
        """The cell of plant set ``plant`` (None: not checked there)."""
        return next((c for c in self.cells if c.plant == plant), None)


@dataclass
class DesignRecord(JsonRecord):
    """A ``design.json`` document (schema ``dualdob.design`` v1); every section optional."""

    schema: str | None = None
    version: int | None = None
    name: str | None = None
    created_by: str | None = None
    family: str | None = None
    Cfa: Compensator | None = None
    Cfp: Compensator | None = None
    models: dict[str, Any] | None = None
    parameters: dict[str, Any] | None = None
    predicted_rejection: PredictedRejection | None = None
    objective: Objective | None = None
    predicted_noise: PredictedNoise | None = None
    constraints: dict[str, ConstraintValue] = field(default_factory=dict)
    dense_check: DenseCheck | None = None
    active_constraints: list[ActiveConstraint] = field(default_factory=list)
    solver: dict[str, Any] | None = None
    optimality: Optimality | None = None
    stability: Stability | None = None
    disk_margins: DiskMargins | None = None
    fallback: Fallback | None = None
    firmware: Firmware | None = None
    notch_box_hz: list[float] | None = None
    jitter: Jitter | None = None
    inputs: Inputs | None = None
    promises: list[Promise] = field(default_factory=list)
    robust_set: dict[str, Any] | None = None
    BY_LABEL: ClassVar[tuple[str, ...]] = ("constraints",)
