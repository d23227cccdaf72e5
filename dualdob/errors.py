"""Exception and warning types of dualdob.

Every error a user can cause with bad input subclasses :class:`DualdobInputError`
(itself a :class:`ValueError`). The command line turns these into one line on
stderr and exit status 2; anything else is an internal error (exit status 1).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = [
    "DualdobInputError",
    "PlatformFileError",
    "DesignFileError",
    "ModelFileError",
    "SweepFileError",
    "SpecificationError",
    "OptionError",
    "UnstableDesignError",
    "DualdobWarning",
    "collect_warnings",
]


class DualdobInputError(ValueError):
    """Bad input from the user: a file, an option or a specification.

    The message names the item, what was given, what was expected, and a way out.
    """


class PlatformFileError(DualdobInputError):
    """A platform description file is missing, malformed or physically invalid."""


class DesignFileError(DualdobInputError):
    """A ``design.json`` file (schema ``dualdob.design``) is missing or malformed."""


class ModelFileError(DualdobInputError):
    """A ``model.json`` file (schema ``dualdob.model``) is missing or malformed."""


class SweepFileError(DualdobInputError):
    """A sweep measurement file (HDF5 ``dualdob.sweep``, CSV or FRF text) is unusable."""


class SpecificationError(DualdobInputError):
    """An option or a specification cannot be met or makes no sense (band, rates, limits)."""


class OptionError(SpecificationError):
    """A specification refused for its options, which the message names by field.

    ``detail`` names options as ``{field}``; :meth:`render` puts a name for each (the command
    line its flags), ``str()`` the field names themselves. With ``field`` the message starts
    with that option.

    Examples
    --------
    >>> e = OptionError("order", "{order} is outside 2..6 for {family} paper")
    >>> str(e)
    'order: order is outside 2..6 for family paper'
    >>> e.render({"order": "--order", "family": "--family"}.get)
    '--order: --order is outside 2..6 for --family paper'
    """

    def __init__(self, field: str | None, detail: str) -> None:
        self.field, self.detail = field, detail
        super().__init__(self.render(lambda f: f))

    def render(self, name: Callable[[str], str | None]) -> str:
        """The message with each option called ``name(field)`` (the field itself where that is None)."""
        def nm(f: str) -> str:
            return name(f) or f

        body = re.sub(r"\{([a-z_][a-z0-9_]*)\}", lambda m: nm(m.group(1)), self.detail)
        return body if self.field is None else f"{nm(self.field)}: {body}"


class UnstableDesignError(DualdobInputError):
    """A design gives an unstable closed loop, so it cannot be simulated or exported."""


class DualdobWarning(UserWarning):
    """Something the user should know about a result that is still returned."""


@contextmanager
def collect_warnings() -> Iterator[list[str]]:
    """Record the :class:`DualdobWarning` messages raised inside the block, in order.

    A result that carries its warnings (model.json's diagnostics, design.json) is built from the
    list, and the command line prints them from there, so the DualdobWarnings are consumed here;
    warnings of other kinds are re-raised on exit. The list is filled when the block ends.

    Examples
    --------
    >>> with collect_warnings() as got:
    ...     warnings.warn("Ta not identifiable", DualdobWarning)
    >>> got
    ['Ta not identifiable']
    """
    got: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DualdobWarning)
        yield got
    for w in caught:
        if issubclass(w.category, DualdobWarning):
            got.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
