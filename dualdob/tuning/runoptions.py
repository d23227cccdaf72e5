"""How a tune runs (not what it is asked for, which is :class:`dualdob.tuning.TuneSpec`).

One record, :class:`RunOptions`, goes from ``dualdob tune`` through
:func:`dualdob.app.api.tune` and :func:`dualdob.tuning.run.tune_compensators` to
:func:`dualdob.tuning.optimize.find_certified_design`, each option under the one name it has
on the command line (``starts``, ``budget_s``, ``certificate``); :class:`Stages` holds the
stage switches the ablation of docs/tuning.md turns off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from dualdob.errors import OptionError

__all__ = ["Stages", "RunOptions", "CERTIFICATES", "EXCHANGE_ROUNDS"]

#: What may certify the design (:attr:`RunOptions.certificate`).
CERTIFICATES = ("cone", "kkt", "cone-programs", "none")
#: Re-solves of the exchange loop at most (:mod:`dualdob.tuning.exchange`; each a dense check, the
#: peaks added and one warm-started SLSQP run).
EXCHANGE_ROUNDS = 6


@dataclass(frozen=True)
class Stages:
    """Switches of the stages (all on by default; the ablation of docs/tuning.md turns each off).

    Attributes
    ----------
    screen : bool
        Screened paper-family starts (off: only the platform's design and three loops).
    refine : bool
        SLSQP from each start (off: the starts themselves go to the certification).
    refine_iter : int
        SLSQP iterations per start, over all working-set rounds (a count: the same work on
        every machine).
    working_set_slack : float
        A row with less slack joins SLSQP's working set (0.1: 2 dB for a dB row).
    lower_order : bool
        Order ``N > 3``: start from the whole search at order ``N - 1``.
    certify_iter : int
        Block-coordinate iterations of the cone programs (``certificate="cone-programs"``).
    max_checked : int
        Refined candidates that may be certified and checked for stability, best first.
    exchange_rounds : int
        Re-solves of the exchange loop at most (:mod:`dualdob.tuning.exchange`; 0: the dense
        check only, so a design it finds beyond the tolerance is refused unless forced).
    nominal_first : bool
        With a confidence region, each start is refined on the nominal rows first and then,
        from there, on every row (off: on every row from the start). The region's plants are
        close to the nominal one, so the second pass starts near its optimum with a small
        working set (docs/tuning.md measures the time and the cost of both).
    """

    screen: bool = True
    refine: bool = True
    refine_iter: int = 200
    working_set_slack: float = 0.1
    lower_order: bool = True
    certify_iter: int = 1
    max_checked: int = 4
    exchange_rounds: int = EXCHANGE_ROUNDS
    nominal_first: bool = True


@dataclass(frozen=True)
class RunOptions:
    """The run options of one tune.

    Attributes
    ----------
    starts : int or None
        Local refinements of the multi-start search (a count, so that the result does not
        depend on the machine's speed or load; ``None``: as many as ``budget_s`` allows).
    budget_s : float
        Safety cap on the search's wall time [s]: no new refinement starts after it (at least
        one runs).
    certificate : str
        ``"cone"`` (default): one cone program (cvxpy + Clarabel) at the refined point whose
        duals are the certificate, checked against the KKT multipliers of the exact problem
        (:mod:`dualdob.tuning.conecert`); ``"kkt"``: those multipliers only
        (:mod:`dualdob.tuning.kkt`, no cvxpy import: faster, the same design);
        ``"cone-programs"``: the block-coordinate cone programs, which may also move the point;
        ``"none"``.
    stages : Stages
        Stage switches (the ablation).
    force : bool
        Return a design that the exchange loop leaves beyond the dense check's tolerance (it is
        refused otherwise); design.json marks it (``dense_check.forced``).

    Examples
    --------
    >>> RunOptions(starts=2).to_dict()
    {'starts': 2, 'budget_s': 60.0}
    >>> RunOptions(starts=0).validate()
    Traceback (most recent call last):
    ...
    dualdob.errors.OptionError: starts: 0 must be at least 1
    """

    starts: int | None = 4
    budget_s: float = 60.0
    certificate: str = "cone"
    stages: Stages = field(default_factory=Stages)
    force: bool = False

    def validate(self) -> None:
        """Refuse meaningless options (named by field, as :meth:`TuneSpec.validate` does).

        Raises
        ------
        OptionError
        """
        if self.starts is not None and self.starts < 1:
            raise OptionError("starts", f"{self.starts} must be at least 1")
        if not (self.budget_s > 0 and math.isfinite(self.budget_s)):
            raise OptionError("budget_s", f"{self.budget_s:g} must be a positive number of seconds")
        if self.certificate not in CERTIFICATES:
            raise OptionError("certificate", f"unknown certificate {self.certificate!r}; choose "
                              + ", ".join(CERTIFICATES))

    def to_dict(self) -> dict[str, Any]:
        """What design.json's ``inputs.options`` records of the run (the search's own effort)."""
        return {"starts": self.starts, "budget_s": self.budget_s, **({"force": True} if self.force else {})}
