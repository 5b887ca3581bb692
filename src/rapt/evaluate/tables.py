"""Results as text: the metrics table and the calibration summary (rich), shared by the CLI and
the demo."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

if TYPE_CHECKING:
    from rapt.calibrate.gates import Calibration

console = Console(soft_wrap=True)
"""Lines are never broken: a path or a note stays whole, for copying and for grep in logs."""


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
    dep = result.get("deployment")
    if dep:
        up = dep["false_alarms_per_hour_upper"]
        rows += [
            ("nominal hours scored", f"{dep['nominal_hours']:.2f}"),
            ("false alarms (events) / per hour", f"{dep['false_alarm_events']} / "
             f"{fmt(dep['false_alarms_per_hour'])}" + ("" if up is None else f" (95% bound {fmt(up)})")),
            ("faulted caught after onset (all / survived)",
             f"{fmt(dep['caught_after_onset'])} / {fmt(dep['caught_survived'])} ({dep['survived']} survived)"),
        ]
    for k, v in rows:
        t.add_row(k, v)
    for f, r in result["per_fault"].items():
        t.add_row(f"  TPR {f} ({r['episodes']} eps)", fmt(r["tpr"]))
    return t


def dump_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=lambda x: x.item() if hasattr(x, "item") else str(x))


def calibration_lines(calib: Calibration) -> list[str]:
    """The calibration's summary (:func:`rapt.calibrate.summary.summary_lines`) as rich markup:
    notes and warnings in yellow."""
    from rapt.calibrate.summary import summary_lines

    out = []
    for line in summary_lines(calib):
        tag, _, rest = line.partition(": ")
        if tag in ("note", "warning") and rest:
            out.append(f"[yellow]{tag}:[/] {escape(rest)}")
        else:
            out.append(escape(line))
    return out
