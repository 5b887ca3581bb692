"""Results as text: the metrics table and the calibration summary (rich), shared by the CLI and
the demo."""

from __future__ import annotations

import json
import math
from typing import Any

from rich.console import Console
from rich.table import Table

console = Console()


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


def calibration_lines(rep: dict[str, Any]) -> list[str]:
    """The calibration's headline: data used, the promised rate and what held-out data showed."""
    lines = [f"calibrated on {rep['n_episodes']} episodes ({rep.get('seconds', 0):.0f} s, "
             f"{rep['n_steps']} scored steps)"]  # fmt: skip
    if rep.get("mode") == "per_hour":
        if "adaptation" in rep:
            a = rep["adaptation"]
            lines.append(f"adapted on {a['minutes']:.1f} min of deployment data: "
                         f"{a['inflated_dims']} dimension(s) inflated, largest x{a['max_inflation']:.2f}")
        line = f"target {rep['target_per_hour']:g} false alarms per hour"
        if "achieved_per_hour" in rep:
            line += (f"; held-out nominal: {rep['holdout_alarm_events']} alarm event(s) in "
                     f"{rep['holdout_hours']:.2f} h = {rep['achieved_per_hour']:.2f}/h, "
                     f"{rep['per_hour_confidence']:.0%} upper bound {rep['per_hour_upper_bound']:.2f}/h")
        lines.append(line)
        lines.append(f"showing {rep['target_per_hour']:g}/h at 95% confidence needs about "
                     f"{rep['hours_needed']:.0f} h of held-out nominal operation without an alarm")
        if rep.get("range_gate") and "range_observed" in rep:
            on, off = len(rep["range_observed"]), len(rep["range_observed_off"])
            lines.append(f"range gate: {rep['range_declared']} channel(s) on a declared envelope, "
                         f"{on} on the observed range ({rep['range_observed_per_hour']:g}/h of the "
                         f"budget), {off} without a range limit")  # fmt: skip
        lines += [f"[yellow]note:[/] {n}" for n in rep.get("notes", [])]
    if "achieved_far" in rep:
        lines.append(f"episode false-alarm rate {rep['achieved_far']:.4f} on {rep['far_episodes']} "
                     f"held-out episodes; {rep['far_confidence']:.0%} upper bound "
                     f"{rep['far_upper_bound']:.4f}")
    if "warning" in rep:
        lines.append(f"[yellow]warning:[/] {rep['warning']}")
    return lines
