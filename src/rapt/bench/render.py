"""Renderers of the benchmark document (:mod:`rapt.bench.document`): Markdown and HTML.

The HTML is one self-contained file: its style comes from :mod:`rapt.bench.report_style`, its
figures are embedded as base64 PNG.
"""

from __future__ import annotations

import base64
import html
import re

from rapt.bench.document import DASH, Figure, Table, document
from rapt.bench.report_style import STYLE

# --------------------------------------------------------------------------- Markdown


def _md_cell(s: str, bold: bool) -> str:
    s = s.replace("|", "\\|")
    return f"**{s}**" if bold and s not in ("", DASH) else s


def _md_table(t: Table) -> str:
    n = len(t.header)
    lines = ["| " + " | ".join(_md_cell(h, False) for h in t.header) + " |"]
    lines.append("|" + "|".join("---" if j < t.left else "---:" for j in range(n)) + "|")
    for i, row in enumerate(t.rows):
        row = (row + [""] * n)[:n]
        lines.append(
            "| " + " | ".join(_md_cell(c, (i, j) in t.bold) for j, c in enumerate(row)) + " |"
        )
    return "\n".join(lines)


def markdown_tables(results: dict) -> str:
    """``results.md``: the run's header, Table 1 (with the ablation, operating-point and
    per-category tables) and Table 2, in Markdown."""
    out = []
    for kind, payload in document(results):
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + payload)
        elif kind == "p":
            out.append(payload)
        elif kind == "ul":
            out.append("\n".join(f"- {it}" for it in payload))
        elif kind == "table":
            out.append(_md_table(payload))
    return "\n\n".join(out) + "\n"


# --------------------------------------------------------------------------- HTML


def _inline(s: str) -> str:
    """Escape, then the Markdown subset the text blocks use: `code`, **bold**, *italic*."""
    out = []
    for k, part in enumerate(re.split(r"`([^`]+)`", html.escape(s))):
        if k % 2:  # inside a code span: verbatim
            out.append(f"<code>{part}</code>")
        else:
            part = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", part)
            out.append(re.sub(r"\*(.+?)\*", r"<i>\1</i>", part))
    return "".join(out)


def _html_table(t: Table) -> str:
    n = len(t.header)
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = []
    for i, row in enumerate(t.rows):
        cells = []
        for j, c in enumerate((row + [""] * n)[:n]):
            txt = _inline(c)
            txt = f"<b>{txt}</b>" if (i, j) in t.bold and c not in ("", DASH) else txt
            cells.append(f'<td class="{"l" if j < t.left else "r"}">{txt}</td>')
        cls = ' class="group"' if i in t.groups and i else ""
        body.append(f"<tr{cls}>{''.join(cells)}</tr>")
    return f'<div class="scroll"><table><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


def _html_figure(fig: Figure, results: dict) -> str:
    try:
        png = fig.draw(results)
    except Exception as exc:  # a figure must never take the report down with it
        return f'<p class="missing">Figure {fig.id} could not be drawn: {html.escape(f"{type(exc).__name__}: {exc}")}</p>'
    if not png:
        return f'<p class="missing">Figure {fig.id}: nothing to draw in these results.</p>'
    data = base64.b64encode(png).decode()
    return (
        f'<figure id="{fig.id}"><img src="data:image/png;base64,{data}" alt="{html.escape(fig.caption)}">'
        f"<figcaption>{html.escape(fig.caption)}</figcaption></figure>"
    )


def html_report(results: dict) -> str:
    """``report.html``: the Markdown's content as HTML plus the figures, embedded as base64 PNG."""
    parts = []
    title = "rapt benchmark"
    for kind, payload in document(results):
        if kind in ("h1", "h2", "h3", "figure-h3"):
            title = payload if kind == "h1" else title
            tag = kind.removeprefix("figure-")
            parts.append(f"<{tag}>{_inline(payload)}</{tag}>")
        elif kind == "p":
            parts.append(f"<p>{_inline(payload)}</p>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in payload) + "</ul>")
        elif kind == "table":
            parts.append(_html_table(payload))
        elif kind == "figure":
            parts.append(_html_figure(payload, results))
    body = "\n".join(parts)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{STYLE}</style></head><body>
{body}
</body></html>
"""
