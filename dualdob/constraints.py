"""The tuner's constraints as records with an identity: id, printed label, unit, the options that move them.

Code keys a constraint by its :attr:`Constraint.id` (``ev.values["acc_dob_attainable"]``); the
label is what reports print and what ``design.json`` files carry (their ``constraints`` and
``dense_check`` sections are keyed by label, so files written before ids existed still read).
The options are :class:`dualdob.tuning.TuneSpec` field names; the command line maps them to its
flags (:func:`dualdob.cli.cmd_tune.flag_of`).

Examples
--------
>>> c = CONSTRAINTS["acc_dob_attainable"]
>>> c.label, c.unit, c.option
('|1 - Ga~ Cfa| where attainable', '1', ('acc_dob_limit',))
>>> by_label("|1 - Ga~ Cfa| where attainable") is c
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, TypeVar

T = TypeVar("T")

__all__ = ["Constraint", "CONSTRAINTS", "by_label", "label_of", "labelled", "small_gain", "disk_margin", "on_region",
           "PLANT_ROWS"]


@dataclass(frozen=True)
class Constraint:
    """One constraint (or reported goal) of a tuning run.

    Attributes
    ----------
    id : str
        Stable key (an identifier: letters, digits and underscores).
    label : str
        As reports print it (and as ``design.json`` keys it).
    unit : str
        ``"dB"`` or ``"1"`` (a ratio) of its value and limit.
    option : tuple of str
        :class:`dualdob.tuning.TuneSpec` fields that move its limit, the first the main one
        (empty: reported only).
    """

    id: str
    label: str
    unit: str
    option: tuple[str, ...] = ()


_ROBUST = ("robust_margin", "robust_ka", "robust_wn", "robust_xi", "robust_latency_frames")
_DISK = ("min_disk_gm_db", "min_disk_pm_deg")
#: Where the small-gain rows are imposed: the model, the measured FRF, the robustness set.
_SG_SETS = {"model": ("model", ("small_gain_margin",)), "frf": ("FRF", ("small_gain_margin",)),
            "robust": ("robust set", _ROBUST)}

_ALL = [
    Constraint("inband_excess", "in-band excess [dB]", "dB", ("max_inband_excess_db",)),
    Constraint("inband_depth", "in-band depth [dB]", "dB", ("max_inband_depth_db",)),
    Constraint("out_band_tol", "out-of-band tolerance [dB]", "dB", ("out_band_tol_db",)),
    Constraint("peak", "peak |E_dual| [dB]", "dB", ("peak_db",)),
    *(Constraint(f"small_gain_{c}_{k}", f"small gain {c.capitalize()} ({label})", "1", opt)
      for k, (label, opt) in _SG_SETS.items() for c in ("cfp", "cfa")),
    Constraint("acc_dob_attainable", "|1 - Ga~ Cfa| where attainable", "1", ("acc_dob_limit",)),
    Constraint("acc_dob_unattainable", "|1 - Ga~ Cfa| where not attainable (reported)", "1"),
    Constraint("acc_only_excess", "ACC-only excess [dB]", "dB", ("acc_only_excess_db",)),
    Constraint("small_gain_cfp_cfa_off", "small gain Cfp with Cfa = 0 (model)", "1", ("small_gain_margin",)),
    *(Constraint(f"disk_margin_{p}", f"disk margin {p}", "1", _DISK) for p in ("u", "r_a", "v")),
    Constraint("noise_increase", "LOS noise increase [dB]", "dB", ("max_noise_increase_db",)),
    Constraint("jitter", "LOS jitter [dB]", "dB", ("objective", "disturbance_psd")),
]

#: The performance and margin rows of one plant (imposed on the nominal model, the confidence
#: region's plants and checked on the measured FRF lines, :mod:`dualdob.tuning.region`).
PLANT_ROWS = ("inband_excess", "inband_depth", "out_band_tol", "peak", "small_gain_cfp_model", "small_gain_cfa_model",
              "acc_dob_attainable", "acc_only_excess", "small_gain_cfp_cfa_off", "disk_margin_u", "disk_margin_r_a",
              "disk_margin_v")
_BASE = {c.id: c for c in _ALL}


def _region_id(cid: str) -> str:
    return cid.removesuffix("_model") + "_region"



_ALL += [Constraint(_region_id(k), f"{_BASE[k].label.replace(' (model)', '')} (confidence region)", _BASE[k].unit,
                    _BASE[k].option) for k in PLANT_ROWS]

#: Every constraint by id.
CONSTRAINTS: dict[str, Constraint] = {c.id: c for c in _ALL}
_BY_LABEL = {c.label: c for c in _ALL}


def by_label(label: str) -> Constraint:
    """The constraint printed as ``label``; a label no version of dualdob wrote (a file edited by
    hand) gets a reported-only constraint of its own, keyed by the label itself.

    Examples
    --------
    >>> by_label("peak |E_dual| [dB]").id
    'peak'
    >>> by_label("my goal").id
    'my goal'
    """
    c = _BY_LABEL.get(label)
    return c if c is not None else Constraint(label, label, "")


def label_of(cid: str) -> str:
    """The printed label of the constraint ``cid`` (an unregistered id is its own label).

    Examples
    --------
    >>> label_of("acc_only_excess")
    'ACC-only excess [dB]'
    """
    return CONSTRAINTS[cid].label if cid in CONSTRAINTS else cid


def labelled(by_id: Mapping[str, T]) -> dict[str, T]:
    """``by_id`` keyed by the constraints' labels instead (as design.json and reports print them).

    Examples
    --------
    >>> labelled({"peak": 1.0})
    {'peak |E_dual| [dB]': 1.0}
    """
    return {label_of(k): v for k, v in by_id.items()}


def small_gain(compensator: str, where: str) -> Constraint:
    """The small-gain constraint of ``compensator`` (``"cfp"``, ``"cfa"``) on ``where``
    (``"model"``, ``"frf"``, ``"robust"``)."""
    return CONSTRAINTS[f"small_gain_{compensator}_{where}"]


def on_region(cid: str) -> Constraint:
    """The same row imposed on the plants of the model's confidence region (``cid`` of :data:`PLANT_ROWS`).

    Examples
    --------
    >>> on_region("small_gain_cfa_model").label
    'small gain Cfa (confidence region)'
    """
    return CONSTRAINTS[_region_id(cid)]


def disk_margin(point: str) -> Constraint:
    """The disk-margin constraint at the break point ``point`` (``"u"``, ``"r_a"``, ``"v"``)."""
    return CONSTRAINTS[f"disk_margin_{point}"]
