r"""A synthetic production lot (``dualdob simulate fleet``): one sweep file per unit and a manifest.

Each unit is the platform with its own true acceleration object
``Ga = Ka s^2 / ((s^2/wn^2 + 2 xi s/wn + 1)(Ta s + 1))`` and CCD latency. The lot's spreads
are stated in :class:`LotSpreads`: every parameter is the platform's value times
``exp(sigma z)`` with ``z`` standard normal (a log-normal scatter of relative width
``sigma``), and the latency is one frame longer with probability ``late_probability``.

Planted outliers (:data:`OUTLIER_KINDS`) replace a unit's draw with a defect:

* ``cracked-flexure``: ``wn x 0.7`` (the spring is softer), ``xi x 3`` (the crack rubs);
* ``loose-mirror``: ``Ka x 0.6`` (part of the torque is lost in the loose mount).

Seeds: the lot seed spawns one :class:`numpy.random.SeedSequence` child per unit
(``SeedSequence(seed).spawn(n)``); a unit's parameters and its sensor-noise seed come from
its own child only, so unit ``k`` is the same unit in a lot of 20 and in a lot of 100. The
seeds, the true values and the defect of every unit go into ``manifest.json``.

The sweeps are the platform's two experiments (:func:`dualdob.sim.sweep_experiments`) with
fewer stepped-sine steps than ``dualdob simulate sweep`` (12 and 8 instead of 30 and 20:
17.7 s and 13.9 s of data per unit instead of 41 s and 32 s); docs/fleet.md gives the
identification accuracy this keeps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from dualdob import __version__
from dualdob.atomic import write_json_atomic
from dualdob.errors import SpecificationError
from dualdob.gaform import ga_rational
from dualdob.platform import Platform, Rates
from dualdob.sweepfile import SweepFile, write_sweep
from dualdob.tuning.families import ga_form_params

from .app import api

__all__ = ["LotSpreads", "OUTLIER_KINDS", "UnitTruth", "LotManifest", "MANIFEST_SCHEMA", "draw_lot", "unit_platform",
           "simulate_lot", "parse_outliers", "FLEET_SWEEP_OPTIONS"]

MANIFEST_SCHEMA = "dualdob.fleet-manifest"

#: Defect name -> multipliers of the unit's drawn (Ka, wn, xi, Ta).
OUTLIER_KINDS: Mapping[str, Mapping[str, float]] = {
    "cracked-flexure": {"Ka": 1.0, "wn": 0.7, "xi": 3.0, "Ta": 1.0},
    "loose-mirror": {"Ka": 0.6, "wn": 1.0, "xi": 1.0, "Ta": 1.0},
}

#: Sweep options of a fleet unit (keyword arguments of :func:`dualdob.sim.sweep_experiments`).
FLEET_SWEEP_OPTIONS: Mapping[str, Any] = {"excitation": "stepped-sine", "accel_steps": 12, "velocity_steps": 8}


@dataclass(frozen=True)
class LotSpreads:
    """Production spreads of a lot: relative (log-normal) standard deviations.

    Attributes
    ----------
    Ka, wn, xi, Ta : float
        ``sigma`` of ``ln`` of each parameter (0.03 is a 3 % spread).
    late_probability : float
        Probability that a unit's CCD latency is one frame longer than the platform's.
    """

    Ka: float = 0.03
    wn: float = 0.02
    xi: float = 0.05
    Ta: float = 0.05
    late_probability: float = 0.1

    def validate(self) -> None:
        for k in ("Ka", "wn", "xi", "Ta"):
            v = getattr(self, k)
            if not (math.isfinite(v) and 0 <= v <= 0.5):
                raise SpecificationError.on(k, f"{v:g} must lie in [0, 0.5] (a relative spread)")
        if not (0 <= self.late_probability <= 1):
            raise SpecificationError.on("late_probability", f"{self.late_probability:g} must lie in [0, 1]")


@dataclass(frozen=True)
class UnitTruth:
    """One unit of a synthetic lot: what the simulation used.

    Attributes
    ----------
    name : str
        Unit name (``unit-0007``), also the sweep file's stem.
    index : int
    seed_entropy : int
    seed_spawn_key : tuple of int
        The unit's ``SeedSequence(entropy, spawn_key=...)``: redraws the unit alone.
    noise_seed : int
        Seed of the unit's sensor noise (passed to ``sweep_experiments``).
    Ka, wn, xi, Ta : float
        True parameters [rad/s^2/V, rad/s, 1, s].
    ccd_latency_frames : int
    outlier : str or None
        Planted defect (a key of :data:`OUTLIER_KINDS`).
    file : str
        Sweep file name, relative to the lot folder.
    """

    name: str
    index: int
    seed_entropy: int
    seed_spawn_key: tuple[int, ...]
    noise_seed: int
    Ka: float
    wn: float
    xi: float
    Ta: float
    ccd_latency_frames: int
    outlier: str | None
    file: str


@dataclass(frozen=True)
class LotManifest:
    """``manifest.json`` of a lot: seeds, spreads, nominal values and every unit's truth."""

    seed: int
    spreads: LotSpreads
    nominal: Mapping[str, float]
    platform: str
    sweep_options: Mapping[str, Any]
    units: Sequence[UnitTruth] = field(default_factory=tuple)

    def to_json(self) -> dict[str, Any]:

        return {"schema": MANIFEST_SCHEMA, "version": 1, "created_by": f"dualdob {__version__} simulate fleet",
                "seed": self.seed, "spreads": asdict(self.spreads),
                "spread_model": "value = nominal * exp(sigma * z), z ~ N(0, 1) per unit and parameter; latency "
                                "nominal + 1 frame with probability late_probability",
                "outlier_kinds": {k: dict(v) for k, v in OUTLIER_KINDS.items()},
                "nominal": dict(self.nominal), "platform": self.platform, "sweep_options": dict(self.sweep_options),
                "units": [{**asdict(u), "seed_spawn_key": list(u.seed_spawn_key)} for u in self.units]}


def parse_outliers(specs: Sequence[str], n_units: int, seed: int) -> dict[int, str]:
    """``KIND[:INDEX]`` items -> {unit index: kind}; a missing index is drawn (seeded) among the free units.

    Raises
    ------
    SpecificationError
        Unknown kind, index out of range, two defects on one unit, more outliers than units.
    """
    out: dict[int, str] = {}
    free_draw: list[str] = []
    for s in specs:
        kind, _, idx = s.partition(":")
        kind = kind.strip()
        if kind not in OUTLIER_KINDS:
            raise SpecificationError.on(None, f"{{outliers}} {s}: unknown defect {kind!r}; use one of "
                                        f"{', '.join(OUTLIER_KINDS)} (optionally :UNIT_INDEX, e.g. cracked-flexure:3)")
        if not idx:
            free_draw.append(kind)
            continue
        try:
            i = int(idx)
        except ValueError:
            raise SpecificationError.on(None, f"{{outliers}} {s}: {idx!r} is not a unit index (0..{n_units - 1})") from None
        if not 0 <= i < n_units:
            raise SpecificationError.on(None, f"{{outliers}} {s}: unit index {i} is outside 0..{n_units - 1}")
        if i in out:
            raise SpecificationError.on(None, f"{{outliers}} {s}: unit {i} already has the defect {out[i]}")
        out[i] = kind
    free = [i for i in range(n_units) if i not in out]
    if len(free_draw) > len(free):
        raise SpecificationError.on("outliers", f"{len(out) + len(free_draw)} outliers for {n_units} units; plant fewer")
    if free_draw:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))  # apart from the units' own streams
        for kind, i in zip(free_draw, rng.choice(free, size=len(free_draw), replace=False)):
            out[int(i)] = kind
    return out


def unit_platform(platform: Platform, unit: UnitTruth) -> Platform:
    """The platform with the unit's true ``Ga`` and CCD latency (observer models unchanged)."""
    rates = Rates(platform.rates.fast_hz, platform.rates.ccd_hz, int(unit.ccd_latency_frames))
    return platform.with_changes(Ga=ga_rational(unit.Ka, unit.wn, unit.xi, unit.Ta), rates=rates)


def draw_lot(platform: Platform, n_units: int, *, seed: int = 0, spreads: LotSpreads = LotSpreads(),
             outliers: Mapping[int, str] | None = None, prefix: str = "unit") -> list[UnitTruth]:
    """Draw ``n_units`` units (module docstring); ``outliers`` maps unit index -> defect."""

    if n_units < 1:
        raise SpecificationError.on("n_units", f"{n_units} must be at least 1")
    spreads.validate()
    nominal = ga_form_params(platform.Ga)
    outliers = dict(outliers or {})
    width = max(4, len(str(n_units - 1)))
    units = []
    for i, ss in enumerate(np.random.SeedSequence(int(seed)).spawn(n_units)):
        rng = np.random.default_rng(ss)
        z = rng.standard_normal(4)
        late = bool(rng.random() < spreads.late_probability)
        noise_seed = int(rng.integers(0, 2 ** 31 - 1))
        vals = {k: float(nominal[k] * math.exp(getattr(spreads, k) * zk)) for k, zk in zip(("Ka", "wn", "xi", "Ta"), z)}
        kind = outliers.get(i)
        if kind is not None:
            vals = {k: v * OUTLIER_KINDS[kind][k] for k, v in vals.items()}
        name = f"{prefix}-{i:0{width}d}"
        units.append(UnitTruth(name=name, index=i, seed_entropy=int(ss.entropy), seed_spawn_key=tuple(ss.spawn_key),
                               noise_seed=noise_seed, ccd_latency_frames=platform.rates.ccd_latency_frames + int(late),
                               outlier=kind, file=f"{name}.h5", **vals))
    return units


def simulate_lot(platform: Platform, folder: str | Path, n_units: int, *, seed: int = 0,
                 spreads: LotSpreads = LotSpreads(), outliers: Mapping[int, str] | None = None,
                 sweep_options: Mapping[str, Any] | None = None,
                 progress: Callable[[int], Any] | None = None) -> LotManifest:
    """Simulate a lot into ``folder``: ``<unit>.h5`` per unit, then ``manifest.json`` (all atomic).

    Parameters
    ----------
    platform : Platform
        The line's platform; each unit's true plant is drawn around its ``Ga``.
    folder : path-like
        Existing, writable folder.
    n_units, seed, spreads, outliers : see :func:`draw_lot`
    sweep_options : mapping, optional
        Keyword arguments of :func:`dualdob.sim.sweep_experiments` (default :data:`FLEET_SWEEP_OPTIONS`).
    progress : callable, optional
        ``progress(1)`` after each unit.

    Returns
    -------
    LotManifest

    Examples
    --------
    >>> import tempfile
    >>> from dualdob.platform import load_platform
    >>> m = simulate_lot(load_platform(), tempfile.mkdtemp(), 2, seed=1, outliers={1: "loose-mirror"})
    >>> [u.outlier for u in m.units]
    [None, 'loose-mirror']
    """

    folder = Path(folder)
    opts = dict(FLEET_SWEEP_OPTIONS if sweep_options is None else sweep_options)
    units = draw_lot(platform, n_units, seed=seed, spreads=spreads, outliers=outliers)
    for u in units:
        sw = api.simulate_sweep(unit_platform(platform, u), seed=u.noise_seed, **opts)
        truth = {**sw.truth, "unit": u.name, "ccd_latency_frames": int(u.ccd_latency_frames),
                 "outlier": u.outlier or "", "lot_seed": int(seed)}
        write_sweep(folder / u.file, SweepFile(experiments=sw.experiments, truth=truth))
        if progress is not None:
            progress(1)
    man = LotManifest(seed=int(seed), spreads=spreads, nominal={**ga_form_params(platform.Ga),
                                                                "ccd_latency_frames": platform.rates.ccd_latency_frames},
                      platform=platform.source, sweep_options=opts, units=tuple(units))
    write_json_atomic(folder / "manifest.json", man.to_json())
    return man
