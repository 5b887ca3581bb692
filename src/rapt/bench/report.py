"""The benchmark report: a ``rapt-bench/1`` results dict -> ``results.md`` (the paper's Tables 1
and 2 in Markdown) and ``report.html`` (the same tables plus figures, one self-contained file that
opens offline).

The pieces: :mod:`rapt.bench.results` (statistics of the results), :mod:`rapt.bench.document`
(the report as blocks), :mod:`rapt.bench.render` (Markdown and HTML), :mod:`rapt.bench.figures`
(the PNG figures). Re-render from a saved run: ``rapt bench report runs/bench/results.json
[--out DIR]`` (:mod:`rapt.cli.bench`).

Any field may be missing (a partial or quick run) and any number may be null or NaN: the report
shows "–" for it and never raises on the content of ``results``.
"""

from __future__ import annotations

from pathlib import Path

from rapt._atomic import atomic_path
from rapt.bench.document import DASH
from rapt.bench.render import html_report, markdown_tables

__all__ = ["DASH", "html_report", "markdown_tables", "write_report"]


def write_report(results: dict, out_dir: Path) -> dict[str, Path]:
    """Write results.md and report.html (figures embedded as base64 PNG, so the HTML is one
    self-contained file that opens offline) into out_dir; returns {"markdown": ..., "html": ...}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"markdown": out_dir / "results.md", "html": out_dir / "report.html"}
    for kind, text in (("markdown", markdown_tables(results)), ("html", html_report(results))):
        with atomic_path(paths[kind]) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return paths

