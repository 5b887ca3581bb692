"""Shared CLI helpers: error display and tables."""

from __future__ import annotations

import functools

import typer
from rich.console import Console

from rapt.errors import RaptError
from rapt.evaluate.tables import calibration_lines, console, dump_json, fmt, metrics_table

err_console = Console(stderr=True)


def friendly(fn):
    """Turn rapt's own errors into a one-line message and exit code 2, without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except RaptError as exc:
            err_console.print(f"[bold red]error:[/] {exc}")
            raise typer.Exit(2) from None

    return wrapper




__all__ = ["calibration_lines", "console", "dump_json", "err_console", "fmt", "friendly",
           "metrics_table"]  # fmt: skip
