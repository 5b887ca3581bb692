"""Shared CLI helpers: error display and tables."""

from __future__ import annotations

import contextlib
import functools
import warnings

import typer
from rich.console import Console
from rich.markup import escape

from rapt.errors import RaptError
from rapt.evaluate.tables import calibration_lines, console, dump_json, fmt, metrics_table

err_console = Console(stderr=True)


def friendly(fn):
    """Turn rapt's own errors into a one-line message and exit code 2, without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with readable_warnings():
                return fn(*args, **kwargs)
        except RaptError as exc:
            err_console.print(f"[bold red]error:[/] {exc}")
            raise typer.Exit(2) from None

    return wrapper


@contextlib.contextmanager
def readable_warnings():
    """Print each distinct Python warning once as one 'warning: ...' line, without the source
    line and file path that Python's default display adds."""
    seen: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
        text = " ".join(str(message).split())
        if text in seen:
            return
        seen.add(text)
        kind = "" if category in (RuntimeWarning, UserWarning) else f" ({category.__name__})"
        err_console.print(f"[yellow]warning{kind}:[/] {escape(text)}", highlight=False)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield




__all__ = ["calibration_lines", "console", "dump_json", "err_console", "fmt", "friendly",
           "metrics_table"]  # fmt: skip
