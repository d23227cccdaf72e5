"""A self-contained HTML report: sections of text, tables and embedded PNG figures.

Figures are embedded as ``data:image/png;base64`` URIs, so the single file can be mailed or
archived without its images. :func:`render` only formats; the content is assembled by
``dualdob.app.report`` from the pipeline's files. It is presentation only, so it lives in
the application layer beside the report (its one user).
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from dualdob.errors import reworded

__all__ = ["Callout", "Figure", "Table", "Beside", "Section", "figure_png", "render"]


@dataclass(frozen=True)
class Figure:
    """An embedded PNG figure with a caption."""

    png: bytes
    caption: str
    name: str


@dataclass(frozen=True)
class Table:
    """A table: header row and body rows (cells already formatted as text)."""

    header: Sequence[str]
    rows: Sequence[Sequence[str]]
    name: str
    caption: str = ""
    text_columns: Sequence[int] = (0,)
    """Columns of text (left-aligned); the others are numbers (right-aligned)."""
    groups: Sequence[tuple[str, int]] = ()
    """Optional row above the header: ``(label, number of columns spanned)``, e.g.
    ``[("", 1), ("three loops", 2)]``; the spans add up to the header's length."""


@dataclass(frozen=True)
class Callout:
    """A highlighted box: a headline, an optional list of lines, and a kind (``ok``, ``fail``, ``warn``)."""

    headline: str
    kind: str = "ok"
    lines: Sequence[str] = ()
    name: str = "callout"


@dataclass(frozen=True)
class Beside:
    """Items laid out side by side (wrapping below each other on a narrow page), e.g. a figure
    and the table of its numbers."""

    items: Sequence[Figure | Table | Callout]


@dataclass(frozen=True)
class Section:
    """A report section: a title, paragraphs, then figures and tables in order."""

    title: str
    paragraphs: Sequence[str] = ()
    items: Sequence[Figure | Table | Callout | Beside] = field(default_factory=tuple)
    preformatted: str = ""


def figure_png(fig: Any) -> bytes:
    """Render a matplotlib figure to PNG bytes and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
h1{border-bottom:2px solid #444}h2{margin-top:2em;border-bottom:1px solid #bbb}
table{border-collapse:collapse;margin:1em 0;font-size:0.92em}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}
th{background:#eee}td:first-child,th:first-child,td.t,th.t{text-align:left}figure{margin:1em 0}figcaption{font-size:0.9em;color:#555}
img{max-width:100%;display:block}.callout{border-left:6px solid;padding:0.5em 1em;margin:1em 0}
.callout p{margin:0.2em 0;font-weight:600}.callout ul{margin:0.3em 0}.ok{border-color:#2a7;background:#eefaf2}
.beside{display:flex;flex-wrap:wrap;gap:1.5em;align-items:flex-start}.beside>figure{flex:1 1 360px;min-width:0;max-width:620px}
.beside>table{flex:0 1 auto}tr.group th{text-align:center}
.fail{border-color:#c33;background:#fdeeee}.warn{border-color:#d90;background:#fff7e6}pre{background:#f6f6f6;padding:0.8em;overflow-x:auto;font-size:0.8em}
"""


def _escaper(name: Callable[[str], str | None] | None) -> Callable[[Any], str]:
    """HTML-escape a text, a worded one with each option called ``name(field)`` (None: by the field)."""
    def esc(text: Any) -> str:
        return html.escape(reworded(text, name) if name is not None else str(text))

    return esc


def _item(out: list[str], item: Any, esc: Callable[[Any], str]) -> None:
    if isinstance(item, Beside):
        out.append("<div class=\"beside\">")
        for it in item.items:
            _item(out, it, esc)
        out.append("</div>")
        return
    if isinstance(item, Callout):
        kind = item.kind if item.kind in ("ok", "fail", "warn") else "warn"
        out.append(f"<div class=\"callout {kind}\" id=\"note-{esc(item.name)}\">"
                   f"<p>{esc(item.headline)}</p>")
        if item.lines:
            out.append("<ul>" + "".join(f"<li>{esc(x)}</li>" for x in item.lines) + "</ul>")
        out.append("</div>")
    elif isinstance(item, Figure):
        b64 = base64.b64encode(item.png).decode("ascii")
        out.append(f"<figure id=\"fig-{esc(item.name)}\"><img alt=\"{esc(item.caption)}\" "
                   f"src=\"data:image/png;base64,{b64}\"><figcaption>{esc(item.caption)}</figcaption></figure>")
    else:
        out.append(f"<table id=\"tab-{esc(item.name)}\">")
        if item.caption:
            out.append(f"<caption>{esc(item.caption)}</caption>")
        if item.groups:
            out.append("<tr class=\"group\">" + "".join(
                f"<th colspan=\"{n}\">{esc(g)}</th>" for g, n in item.groups) + "</tr>")
        # a text column's header sits over its left-aligned cells, a number column's over its right-aligned ones
        out.append("<tr>" + "".join(f"<th class=\"t\">{esc(h)}</th>" if j in item.text_columns else
                                    f"<th>{esc(h)}</th>" for j, h in enumerate(item.header)) + "</tr>")
        for row in item.rows:
            out.append("<tr>" + "".join(
                (f"<td class=\"t\">{esc(c)}</td>" if j in item.text_columns else f"<td>{esc(c)}</td>")
                for j, c in enumerate(row)) + "</tr>")
        out.append("</table>")


def render(title: str, sections: Sequence[Section], *, subtitle: str = "",
           name: Callable[[str], str | None] | None = None) -> str:
    """The whole HTML document as a string; a worded text (:class:`dualdob.errors.Worded`) calls
    each option ``name(field)`` (default: by its field, the API's reading)."""
    esc = _escaper(name)
    out = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\"><link rel=\"icon\" href=\"data:,\">",
           f"<title>{esc(title)}</title><style>{_CSS}</style></head><body>",
           f"<h1>{esc(title)}</h1>"]
    if subtitle:
        out.append(f"<p>{esc(subtitle)}</p>")
    for sec in sections:
        out.append(f"<section><h2>{esc(sec.title)}</h2>")
        for p in sec.paragraphs:
            out.append(f"<p>{esc(p)}</p>")
        for item in sec.items:
            _item(out, item, esc)
        if sec.preformatted:
            out.append(f"<pre>{esc(sec.preformatted)}</pre>")
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
