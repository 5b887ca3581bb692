"""A calibration in a few lines of text: the one summary ``rapt calibrate``, ``rapt info``, the
demo and the reports print.

Plain text; a line that starts with ``note:`` or ``warning:`` is one (the CLI colours them).
"""

from __future__ import annotations

import math
from dataclasses import fields

from rapt._text import duration
from rapt.calibrate.gates import Calibration, GateConfig
from rapt.calibrate.report import DeploymentReport

_SHOWN = ("mode", "target_per_hour", "use_range", "use_cusum", "warmup_steps", "persistence_k",
          "persistence_n", "latch")  # fmt: skip
"""Always named; every other setting is named where it differs from its default."""


def describe_gates(cfg: GateConfig) -> str:
    """The gate settings in one line: the main ones, then any other that is not its default."""
    onoff = lambda b: "on" if b else "off"  # noqa: E731
    parts = [f"mode {cfg.mode}"]
    if cfg.mode == "per_hour":
        parts.append(f"target {cfg.target_per_hour:g}/h")
    parts.append(f"range {onoff(cfg.use_range)}")
    if cfg.mode == "per_hour":
        parts.append(f"cusum {onoff(cfg.use_cusum)}")
    parts += [f"warmup {cfg.warmup_steps}",
              f"persistence {cfg.persistence_k}/{cfg.persistence_n}", f"latch {onoff(cfg.latch)}"]
    default = type(cfg)()
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if f.name not in _SHOWN and v != getattr(default, f.name):
            parts.append(f"{f.name} {v:g}" if isinstance(v, float) else f"{f.name} {v}")
    return ", ".join(parts)


def deployment_line(dep: DeploymentReport) -> str:
    """The cross-validated false-alarm rate of a calibration on robot logs."""
    length = duration(dep.minutes * 60)
    r = dep.rate
    return (f"deployment false alarms (calibrated on {length} of logs: {dep.source}): "
            f"{r.per_hour:.2f} per hour cross-validated ({r.events} in {length}), "
            f"{r.confidence:.0%} upper bound {r.upper_bound:.2f} per hour; target "
            f"{dep.target_per_hour:g} per hour")  # fmt: skip


def staleness_line(staleness: dict) -> str:
    """What the staleness guard the monitor runs by default watches (its fitted statistics)."""
    exempt = sum(bool(e) for e in staleness.get("exempt", []))
    noisy = staleness.get("noisy")
    n = len(staleness.get("max_run", []))
    kinds = "" if noisy is None else (
        f": {sum(bool(x) for x in noisy)} noisy, {n - exempt - sum(bool(x) for x in noisy)} steady")
    return (f"staleness guard (on by default, --no-staleness turns it off): {n - exempt} of {n} "
            f"channel(s) watched for a frozen value{kinds}"
            + (f"; {exempt} constant in calibration, never flagged" if exempt else ""))


def summary_lines(calib: Calibration) -> list[str]:
    """The calibration's headline: data used, gates, the promised rate and what held-out data
    (and robot logs) showed, then its notes and warnings."""
    rep, cfg = calib.report, calib.config
    seconds = f"{rep.seconds:.0f} s, " if rep.seconds is not None else ""
    lines = [f"calibrated on {rep.n_episodes} episodes ({seconds}{rep.n_steps} scored steps)",
             f"gates: {describe_gates(cfg)}"]  # fmt: skip
    if rep.mode == "per_hour":
        if rep.adaptation:
            a = rep.adaptation
            lines.append(f"adapted on {a['minutes']:.1f} min of deployment data: "
                         f"{a['inflated_dims']} dimension(s) inflated, largest "
                         f"x{a['max_inflation']:.2f}")  # fmt: skip
        target = rep.target_per_hour if rep.target_per_hour is not None else cfg.target_per_hour
        line = f"target {target:g} false alarms per hour"
        if rep.held_out is not None:
            h = rep.held_out
            line += (f"; held-out nominal: {h.events} alarm event(s) in {h.hours:.2f} h = "
                     f"{h.per_hour:.2f}/h, {h.confidence:.0%} upper bound {h.upper_bound:.2f}/h")
        lines.append(line)
        if rep.hours_needed is not None:
            lines.append(f"showing {target:g}/h at {cfg.confidence:.0%} confidence needs about "
                         f"{rep.hours_needed:.0f} h of held-out nominal operation without an "
                         "alarm")  # fmt: skip
        fit = rep.fit
        if fit.get("range_gate") and "range_observed" in fit:
            on, off = len(fit["range_observed"]), len(fit["range_observed_off"])
            lines.append(f"range gate: {fit['range_declared']} channel(s) on a declared "
                         f"envelope, {on} on the observed range "
                         f"({fit['range_observed_per_hour']:g}/h of the budget"
                         + (f"; {len(fit['range_conflicts'])} of them declared, but passed by the "
                            "calibration data" if fit.get("range_conflicts") and
                            cfg.declared_conflict == "observe" else "")
                         + f"), {off} without a range limit")  # fmt: skip
    elif math.isfinite(calib.risk_scale) and calib.risk_scale != 1.0:
        lines.append(f"risk scale {calib.risk_scale:.3f}")
    if calib.staleness is not None:
        lines.append(staleness_line(calib.staleness))
    if rep.far is not None:
        f = rep.far
        lines.append(f"episode false-alarm rate {f.achieved:.4f} on {f.episodes} held-out "
                     f"episodes; {f.confidence:.0%} upper bound {f.upper_bound:.4f}")
    if rep.deployment is not None:
        lines.append(deployment_line(rep.deployment))
    lines += [f"note: {n}" for n in rep.notes]
    for w in (rep.warning, rep.deployment.warning if rep.deployment else None):
        if w:
            lines.append(f"warning: {w}")
    return lines


__all__ = ["deployment_line", "describe_gates", "staleness_line", "summary_lines"]
