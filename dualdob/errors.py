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
from typing import TypeVar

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


E = TypeVar("E", bound="DualdobInputError")


class DualdobInputError(ValueError):
    """Bad input from the user: a file, an option or a specification.

    The message names the item, what was given, what was expected, and a way out. An option is
    named by its field (a stable identifier: the keyword of the API, the dataclass field), never
    by a command-line flag: build such a message with :meth:`on`, which writes the fields as
    ``{field}`` in a template. ``str()`` shows the field names; the command line rewords the
    message with its flags (:meth:`name_options`).

    Attributes
    ----------
    field : str or None
        The option the message starts with (``"field: ..."``); None: it starts otherwise.
    detail : str or None
        The message after that start, naming options as ``{field}``; None: a message of plain
        text (braces in it are text).

    Examples
    --------
    >>> e = DualdobInputError.on("n_units", "0 must be at least 1; or pass {model}")
    >>> str(e), e.fields
    ('n_units: 0 must be at least 1; or pass model', ('n_units', 'model'))
    >>> e.render({"n_units": "--units"}.get)
    '--units: 0 must be at least 1; or pass model'
    """

    field: str | None = None
    detail: str | None = None

    @classmethod
    def on(cls: type[E], field: str | None, detail: str) -> E:
        """An error of this class whose message names options by field.

        Parameters
        ----------
        field : str or None
            The option the message starts with (rendered ``"name: detail"``); None: no such start.
        detail : str
            The message, each option written ``{field}`` (an identifier; another command's option
            ``{command.field}``, e.g. ``{identify.ga_form}``). A value pasted into it must not itself
            hold such a brace pair.
        """
        exc = cls(_rendered(field, detail, _itself))
        exc.field, exc.detail = field, detail
        return exc

    @property
    def fields(self) -> tuple[str, ...]:
        """The options the message names, in order, each once (empty for a plain message)."""
        if self.detail is None:
            return ()
        named = ([self.field] if self.field else []) + _FIELD.findall(self.detail)
        return tuple(dict.fromkeys(named))

    @property
    def template(self) -> str:
        """The message with its options as ``{field}``, for a message that quotes this one
        (``SpecificationError.on(None, f"{exc.template}; ...")``); a plain message as it is."""
        if self.detail is None:
            return str(self)
        return self.detail if self.field is None else f"{{{self.field}}}: {self.detail}"

    def render(self, name: Callable[[str], str | None]) -> str:
        """The message with each option called ``name(field)`` (the field itself where that is None)."""
        return str(self) if self.detail is None else _rendered(self.field, self.detail, name)

    def name_options(self, name: Callable[[str], str | None]) -> None:
        """Reword the message in place with each option called ``name(field)`` (the command line's flags)."""
        if self.detail is not None:
            self.args = (self.render(name),)


#: A field in a message template: ``{band_hz}``, ``{Ka}``; another command's, ``{identify.ga_form}``.
_FIELD = re.compile(r"\{([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)\}", re.ASCII)


def _itself(field: str) -> str:
    """What an API caller reads for ``field``: the field (of a dotted one, its last part)."""
    return field.rsplit(".", 1)[-1]


def _rendered(field: str | None, detail: str, name: Callable[[str], str | None]) -> str:
    """``detail`` with each ``{field}`` called ``name(field)`` (or the field), after ``field: `` if given."""
    def nm(f: str) -> str:
        return name(f) or _itself(f)

    body = _FIELD.sub(lambda m: nm(m.group(1)), detail)
    return body if field is None else f"{nm(field)}: {body}"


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

    ``OptionError(field, detail)`` is ``SpecificationError.on(field, detail)`` with a class of
    its own (:meth:`DualdobInputError.on`).

    Examples
    --------
    >>> e = OptionError("order", "{order} is outside 2..6 for {family} paper")
    >>> str(e)
    'order: order is outside 2..6 for family paper'
    >>> e.render({"order": "--order", "family": "--family"}.get)
    '--order: --order is outside 2..6 for --family paper'
    """

    def __init__(self, field: str | None, detail: str) -> None:
        super().__init__(_rendered(field, detail, _itself))
        self.field, self.detail = field, detail

    @classmethod
    def on(cls: type[E], field: str | None, detail: str) -> E:
        """``OptionError(field, detail)``."""
        return cls(field, detail)  # type: ignore[call-arg]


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
