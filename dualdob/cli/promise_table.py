"""The promise table of ``dualdob tune``'s printout: each constraint's worst value on every plant set.

Rendered from the design record's ``promises`` (:class:`dualdob.designdoc.Promise`), one line
per constraint, one column per plant set (model, dense grid, measured FRF lines, confidence
region), each cell the worst value and ``ok`` or ``NO``; the region's cell gives the share of
drawn plants that hold.
"""

from __future__ import annotations

from dualdob.designdoc import DesignRecord, PromiseCell

__all__ = ["promise_lines", "PLANT_SETS"]

#: The plant sets, in column order, with their headers.
PLANT_SETS = (("model", "model"), ("dense", "dense grid"), ("measured", "measured FRF"), ("region", "region"))


def _cell(c: PromiseCell | None) -> str:
    if c is None or c.value is None:
        return "-"
    mark = "ok" if c.holds else "NO"
    if c.plant == "region" and c.share is not None:
        return f"{c.value:.4g} {100 * c.share:.0f}% {mark}"
    if c.plant == "measured" and c.noise_sd:
        return f"{c.value:.4g}+-{c.noise_sd:.2g} {mark}"
    return f"{c.value:.4g} {mark}"


def promise_lines(rec: DesignRecord) -> list[str]:
    """The table's lines (empty when the record has no promises).

    Examples
    --------
    >>> from dualdob.designdoc import Promise
    >>> rec = DesignRecord(promises=[Promise("peak", "peak |E_dual| [dB]", "dB", 6.0,
    ...                                      [PromiseCell("model", 3.18, 370.0, True)])])
    >>> print("\\n".join(promise_lines(rec)))  # doctest: +NORMALIZE_WHITESPACE
    promises (worst value, ok/NO):  limit | model | dense grid | measured FRF | region
      peak |E_dual| [dB]                6 | 3.18 ok | - | - | -
    """
    if not rec.promises:
        return []
    used = [(k, h) for k, h in PLANT_SETS if any(p.on(k) is not None for p in rec.promises)]
    heads = " | ".join(h for _, h in PLANT_SETS)
    out = [f"promises (worst value, ok/NO):  limit | {heads}"]
    width = max(len(p.label or p.constraint) for p in rec.promises)
    for p in rec.promises:
        cells = " | ".join(_cell(p.on(k)) for k, _ in PLANT_SETS)
        lim = "-" if p.limit is None else f"{p.limit:.4g}"
        out.append(f"  {(p.label or p.constraint):<{width}} {lim:>7} | {cells}")
    notes = []
    if any(k == "measured" for k, _ in used):
        notes.append("measured: the FRF lines in place of Ga~ (the in-band rows on the lines inside the band), +- one "
                     "sd of the lines' noise, ok within two")
    if any(k == "region" for k, _ in used):
        reg = next(c for p in rec.promises if (c := p.on("region")) is not None)
        notes.append(f"region: the share of {reg.n_plants} plants drawn from Ga~'s covariance that hold")
    if notes:
        out.append("  (" + "; ".join(notes) + ")")
    return out
