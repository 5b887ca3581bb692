"""Shared CLI helpers: error display and tables."""

from __future__ import annotations

import functools
import json
import math
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from rapt.errors import RaptError

console = Console()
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


def fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else f"{x:.3f}"
    return str(x)


def metrics_table(result: dict[str, Any], title: str) -> Table:
    t = Table(title=title, show_header=True)
    t.add_column("metric")
    t.add_column("value", justify="right")
    ss, op, dd = result["safety_score"], result["operating_point"], result["detection_delay"]
    rows = [
        ("episodes (nominal / anomalous)", f"{result['episodes']} ({result['nominal']} / {result['anomalous']})"),
        ("episode AUROC", fmt(result["episode_auroc"])),
        ("step AUROC", fmt(result["step_auroc"])),
        (f"Safety Score (TPR @ {100 * ss.get('target_fpr', 0.005):g}% FPR)", fmt(ss["tpr"])),
        ("  FPR resolution (1 / nominal episodes)", fmt(ss["resolution"])),
        ("calibrated point: TP / FN / TN / FP", f"{op['tp']} / {op['fn']} / {op['tn']} / {op['fp']}"),
        ("calibrated point: TPR / FPR", f"{fmt(op['tpr'])} / {fmt(op['fpr'])}"),
        ("detection delay median / p90 (s)", f"{fmt(dd['median_s'])} / {fmt(dd['p90_s'])}"),
        ("alarms before onset (anomalous eps)", str(dd["n_early_alarm"])),
    ]
    for k, v in rows:
        t.add_row(k, v)
    for f, r in result["per_fault"].items():
        t.add_row(f"  TPR {f} ({r['episodes']} eps)", fmt(r["tpr"]))
    return t


def dump_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=lambda x: x.item() if hasattr(x, "item") else str(x))
