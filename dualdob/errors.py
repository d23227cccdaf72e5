"""Exception and warning types of dualdob, and the texts that name options by field.

Every error a user can cause with bad input subclasses :class:`DualdobInputError`
(itself a :class:`ValueError`). The command line turns these into one line on
stderr and exit status 2; anything else is an internal error (exit status 1).

A message names an option by its field (the API keyword, the dataclass field), never by a
command-line flag: its template writes the field as ``{field}``. Errors and warnings carry their
template (:meth:`DualdobInputError.on`, :meth:`DualdobWarning.on`); a text returned as data (a
warning in a list, a note in model.json, a report's line) is a :class:`Worded`. ``str()`` of each
shows the fields, what an API caller passed; the command line renders them with its flags
(:func:`reworded`, :mod:`dualdob.cli.optionnames`).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = [
    "OptionText",
    "DualdobInputError",
    "PlatformFileError",
    "DesignFileError",
    "ModelFileError",
    "SweepFileError",
    "SpecificationError",
    "OptionError",
    "UnstableDesignError",
    "DualdobWarning",
    "Worded",
    "template_of",
    "reworded",
    "warning_text",
    "collect_warnings",
]


E = TypeVar("E", bound="OptionText")


class OptionText:
    """A message (of an exception or a warning) that may name options by field, as a template.

    Attributes
    ----------
    field : str or None
        The option the message starts with (``"field: ..."``); None: it starts otherwise.
    detail : str or None
        The message after that start, naming options as ``{field}``; None: a message of plain
        text (braces in it are text).
    """

    field: str | None = None
    detail: str | None = None
    args: tuple[Any, ...]

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        if len(args) == 1 and isinstance(args[0], Worded):
            # a message made of a worded text keeps its template (the CLI rewords it)
            self.field, self.detail = None, args[0].template

    @classmethod
    def on(cls: type[E], field: str | None, detail: str) -> E:
        """A message of this class that names options by field.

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


class DualdobInputError(OptionText, ValueError):
    """Bad input from the user: a file, an option or a specification.

    The message names the item, what was given, what was expected, and a way out. An option is
    named by its field (a stable identifier: the keyword of the API, the dataclass field), never
    by a command-line flag: build such a message with :meth:`on`, which writes the fields as
    ``{field}`` in a template (or pass a :class:`Worded`). ``str()`` shows the field names; the
    command line rewords the message with its flags (:meth:`name_options`).

    Examples
    --------
    >>> e = DualdobInputError.on("n_units", "0 must be at least 1; or pass {model}")
    >>> str(e), e.fields
    ('n_units: 0 must be at least 1; or pass model', ('n_units', 'model'))
    >>> e.render({"n_units": "--units"}.get)
    '--units: 0 must be at least 1; or pass model'
    """


class Worded(str):
    """A text that names options by field: the API's reading, carrying its template.

    For a text returned as data rather than raised: a warning in a list, a note or a reason in
    model.json, a line of the report. The string is the text with each ``{field}`` called by the
    field (an API caller's reading; ``{command.field}`` reads as ``field``); :meth:`render` calls
    each option otherwise (the command line: by its flag). A text built from worded pieces pastes
    their :func:`template_of`: any other string operation leaves a plain string (the API's reading).

    Parameters
    ----------
    template : str
        The text, each option written ``{field}`` (:meth:`DualdobInputError.on`).

    Examples
    --------
    >>> w = Worded("fitted as continuous; {sampling} zoh fits through the hold")
    >>> w, w.fields
    ('fitted as continuous; sampling zoh fits through the hold', ('sampling',))
    >>> w.render({"sampling": "--sampling"}.get)
    'fitted as continuous; --sampling zoh fits through the hold'
    """

    template: str

    def __new__(cls, template: str) -> Worded:
        text = super().__new__(cls, _rendered(None, template, _itself))
        text.template = template
        return text

    def __getnewargs__(self) -> tuple[str]:     # a copy or a pickle keeps the template, not the reading
        return (self.template,)

    @property
    def fields(self) -> tuple[str, ...]:
        """The options the text names, in order, each once."""
        return tuple(dict.fromkeys(_FIELD.findall(self.template)))

    def render(self, name: Callable[[str], str | None]) -> str:
        """The text with each option called ``name(field)`` (the field itself where that is None)."""
        return _rendered(None, self.template, name)


def template_of(text: Any, of: str | None = None) -> str:
    """The template of a worded text, error or warning (its options as ``{field}``); a plain one as it is.

    What a text that quotes another pastes: ``Worded(f"{template_of(reason)} (written anyway)")``.

    Parameters
    ----------
    text : Worded, OptionText or any
        The text quoted.
    of : str, optional
        The command whose options ``text`` names (``"export"``), for a text that another command
        shows (the report quotes export's refusal): its undotted fields are written ``{of.field}``,
        so each is still the flag of the command it belongs to.

    Examples
    --------
    >>> template_of(Worded("pass {formats} or {identify.ga_form}"), of="export")
    'pass {export.formats} or {identify.ga_form}'
    """
    t = text.template if isinstance(text, (Worded, OptionText)) else str(text)
    if of is None or not isinstance(text, (Worded, OptionText)):
        return t
    return _FIELD.sub(lambda m: "{" + (m[1] if "." in m[1] else f"{of}.{m[1]}") + "}", t)


def reworded(data: Any, name: Callable[[str], str | None]) -> Any:
    """``data`` with each worded text, error or warning rendered with ``name`` (a plain ``str``).

    Dicts, lists, tuples and sets are followed (the JSON shape of model.json, a list of warnings);
    any other value is returned as it is.

    Examples
    --------
    >>> reworded({"why": [Worded("pass {force}"), "plain"], "n": 3}, {"force": "--force"}.get)
    {'why': ['pass --force', 'plain'], 'n': 3}
    """
    if isinstance(data, (Worded, OptionText)):
        return data.render(name)
    if isinstance(data, dict):
        return {k: reworded(v, name) for k, v in data.items()}
    if isinstance(data, (list, tuple, set, frozenset)):
        # a named tuple is rebuilt field by field; other sequences and sets as lists (JSON has no more)
        items = [reworded(v, name) for v in data]
        if isinstance(data, tuple) and hasattr(data, "_fields"):
            return type(data)(*items)
        return tuple(items) if isinstance(data, tuple) else items
    return data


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

    def __reduce__(self) -> tuple[Any, ...]:
        # built from (field, detail), not from the message: a pickle (a fleet worker's error) must say so
        return type(self), (self.field, self.detail), {k: v for k, v in self.__dict__.items() if k not in ("field", "detail")}

    @classmethod
    def on(cls: type[E], field: str | None, detail: str) -> E:
        """``OptionError(field, detail)``."""
        return cls(field, detail)  # type: ignore[call-arg]


class UnstableDesignError(DualdobInputError):
    """A design gives an unstable closed loop, so it cannot be simulated or exported."""


class DualdobWarning(OptionText, UserWarning):
    """Something the user should know about a result that is still returned.

    Like an error's, its message names options by field (:meth:`on`, or a :class:`Worded` as
    the message: ``warnings.warn(Worded("..."), DualdobWarning)``); the command line prints it
    with its flags.

    Examples
    --------
    >>> w = DualdobWarning.on(None, "written because of {force}")
    >>> str(w), w.render({"force": "--force"}.get)
    ('written because of force', 'written because of --force')
    """


def warning_text(message: Warning | str) -> str:
    """The text of a warning's message: a :class:`Worded` when it names options, else a plain ``str``."""
    if isinstance(message, OptionText) and message.detail is not None:
        return Worded(message.template)
    return str(message)


@contextmanager
def collect_warnings() -> Iterator[list[str]]:
    """Record the :class:`DualdobWarning` messages raised inside the block, in order.

    A result that carries its warnings (model.json's diagnostics, design.json) is built from the
    list, and the command line prints them from there, so the DualdobWarnings are consumed here;
    warnings of other kinds are re-raised on exit. The list is filled when the block ends; a
    message that names options is recorded as a :class:`Worded` (:func:`warning_text`).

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
            got.append(warning_text(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
