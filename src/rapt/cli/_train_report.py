"""What ``rapt train`` tells the user first: false alarms cross-validated over held-out segments.

The segments are the validation and calibration episodes, which the weights never trained on
(validation only chose when to stop), cut into pieces of at most ``chunk_s`` seconds. Ten-fold
cross-validation (:func:`rapt.monitor.calibrate.cross_validate`): each fold's pieces are scored
by gates fitted, with the rule of the final calibration, on the other pieces (90 % of the data),
so the figure estimates the deployed gates, and it exists even when the calibration split is too
small to hold out a part of its own.
"""

from __future__ import annotations

from typing import Any

from rapt._text import duration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes

MOST_STEPS = 0.5
"""A held-out anomalous-step share above this is "most nominal steps": said loudly."""


def _pieces(held: Episodes, chunk_s: float, min_steps: int) -> Episodes:
    from rapt.robot_io.calibrate_logs import chunk_episodes

    total_s = held.n_steps * held.dt
    piece_s = min(chunk_s, total_s / 4.0)  # at least four pieces
    return chunk_episodes(held, max(min_steps, int(round(piece_s / held.dt))))


def heldout_cv(ckpt: Checkpoint, held: Episodes, gate_cfg, chunk_s: float = 10.0) -> dict[str, Any]:
    """Cross-validated alarm events per hour (:func:`rapt.monitor.calibrate.cross_validate`),
    with the upper bound at the gates' ``confidence``, over ``held``."""
    from rapt.monitor.calibrate import cross_validate
    from rapt.monitor.scorer import Scorer

    chunks = _pieces(held, chunk_s, gate_cfg.warmup_steps + 2)
    rep: dict[str, Any] = {"pieces": len(chunks), "held_out_minutes": held.n_steps * held.dt / 60,
                           "confidence": gate_cfg.confidence,
                           "target_per_hour": gate_cfg.target_per_hour}  # fmt: skip
    if len(chunks) < 2:
        rep["warning"] = (f"{held.n_steps * held.dt:.1f} s of held-out data: too little to "
                          "cross-validate the false-alarm rate; record more nominal data")
        return rep
    cv = cross_validate(ckpt, Scorer(ckpt).score_episodes(chunks), gate_cfg)
    rate, flagged, steps = cv.rate, cv.flagged_steps, cv.steps
    rep["folds"] = cv.folds
    rep.update({
        "events": rate.events,
        "hours": rate.hours,
        "per_hour": rate.per_hour,
        "per_hour_upper": rate.upper_bound,
        "anomalous_step_share": flagged / max(steps, 1),
        "events_by_gate": rate.events_by_gate,
    })  # fmt: skip
    return rep


def headline(cv: dict[str, Any], target_per_hour: float) -> list[str]:
    """The lines printed first after training."""
    if "per_hour" not in cv:
        return [f"[bold yellow]warning:[/] {cv['warning']}"]
    gates = ", ".join(f"{g} {n}" for g, n in sorted(cv["events_by_gate"].items()))
    lines = [
        f"[bold]false alarms per hour, cross-validated on {duration(60 * cv['held_out_minutes'])} of "
        f"held-out segments: {cv['per_hour']:.1f}/h[/] ({cv['events']} alarm event(s) in "
        f"{cv['pieces']} pieces; {cv['confidence']:.0%} upper bound {cv['per_hour_upper']:.1f}/h; "
        f"target {target_per_hour:g}/h); anomalous held-out steps {cv['anomalous_step_share']:.1%}"
        + (f"; by gate: {gates}" if gates else "")
    ]
    if cv["anomalous_step_share"] > MOST_STEPS:
        lines.append(
            f"[bold red]warning: this monitor flags {cv['anomalous_step_share']:.0%} of held-out "
            "nominal steps[/]: do not deploy it; see the fit line below, and train on more "
            "nominal data or a smaller model (--preset micro, tiny or small; the default, auto, "
            "picks one by validation)"
        )
    elif cv["per_hour_upper"] > 0 and cv["per_hour"] > 10 * target_per_hour:
        lines.append(f"[yellow]warning:[/] held-out false alarms {cv['per_hour']:.1f}/h are more "
                     f"than 10 times the target {target_per_hour:g}/h")  # fmt: skip
    return lines


def fit_line(fit: dict[str, Any]) -> str:
    line = (f"fit: training NLL {fit['train_nll']:.2f}, validation NLL {fit['val_nll']:.2f} "
            f"(gap {fit['gap_nats']:.2f} nats per dimension per step; the warning is above "
            f"{fit['gap_threshold_nats']:g})")
    if "warning" in fit:
        line += f"\n[bold yellow]warning:[/] {fit['warning']}"
    if "note" in fit.get("learning", {}):
        line += f"\n[yellow]note:[/] {fit['learning']['note']}"
    return line


def capacity_line(cap: dict[str, Any]) -> str:
    tried = ", ".join(f"{c['preset']} ({c['parameters']:,} parameters) val NLL {c['val_nll']:.2f}"
                      for c in cap["candidates"])  # fmt: skip
    extra = "".join(f"; small data: {k}={v}" for k, v in cap.get("small_data_settings", {}).items())
    return (f"auto: kept {cap['chosen']} for {cap['train_values']:,} training values "
            f"(the data rule allows {cap['rule']}); tried {tried}{extra}")


def train_summary(record: dict[str, Any], cv: dict[str, Any] | None,
                  target_per_hour: float | None) -> list[str]:  # fmt: skip
    """``rapt train``'s result, the held-out false-alarm figure first."""
    if cv is not None:
        target_per_hour = target_per_hour or cv.get("target_per_hour") or 0.1
    lines = headline(cv, target_per_hour) if cv is not None else []
    if "capacity" in record:
        lines.append(capacity_line(record["capacity"]))
    if "fit" in record:
        lines.append(fit_line(record["fit"]))
    if "threads_reason" in record:
        lines.append(f"threads: {record['threads_reason']}")
    return lines
