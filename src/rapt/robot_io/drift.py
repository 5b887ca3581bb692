"""Drift report: how far a deployment's scores sit from the calibration, over time and per body part.

For every scored step and dimension the normalised score is ``(l_ti - base_i) / (thr_i - base_i)``
with the calibration's median ``base`` and local threshold ``thr``: 0 is typical of the
(simulation) calibration data, 1 is the alarm threshold. Per declared body part
(:data:`rapt.channels.BODY_PARTS`: ``left_leg``, ``torso``, ``imu``, ...) and per body part and
channel role (``left_leg/joint_pos``, ``imu/gyro``, ...) the report gives the mean of this over
the group's dimensions in consecutive windows of ``window_s`` seconds, the excess NLL over the median in nats,
and a least-squares trend per hour (only over at least ``min_trend_s``, 5 min, of log: a
minute of data says nothing about an hour). A group whose last third of windows averages above
``drift_level`` (default 0.3) is flagged as drifting, even when no single step alarms.

The range gate counts too: per group, the fraction of steps with any channel outside the
calibrated (or declared) range; a group is also drifting when that fraction in its last third of
windows exceeds ``range_level``. The report's ``anomalous_fraction`` is the monitor's own
decision (all gates, persistence included), the same number ``rapt score`` gives.

Groups come from the checkpoint's channel schema only (a mapping's ``group:`` and ``kind:``, a
role map's ``group``, the simulator's schema); a channel without a declared body part is in
``unknown``, one without a declared role in no role subgroup. Nothing is read from the names.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from rapt._text import duration
from rapt.checkpoint import Checkpoint
from rapt.monitor.scorer import Scorer
from rapt.robot_io.resample import Resampled


def _groups(ckpt: Checkpoint) -> dict[str, list[int]]:
    """Declared body part (``unknown`` if none) and body part / declared role."""
    groups: dict[str, list[int]] = {}
    for i, spec in enumerate(ckpt.channel_schema().channels):
        part = spec.body_part
        groups.setdefault(part, []).append(i)
        if spec.role != "other":  # finer groups: a drift in a few sensors is not averaged away
            groups.setdefault(f"{part}/{spec.role}", []).append(i)
    return {
        g: idx for g, idx in groups.items() if not ("/" in g and idx == groups[g.split("/")[0]])
    }


def drift_report(
    ckpt: Checkpoint,
    log: Resampled,
    window_s: float = 10.0,
    drift_level: float = 0.3,
    range_level: float = 0.05,
    min_trend_s: float = 300.0,
) -> dict[str, Any]:
    """Windowed per-group drift of ``log`` relative to the checkpoint's calibration."""
    cal = ckpt.require_calibration()
    traces = Scorer(ckpt).score_episodes(log.episodes)
    times, rel, excess, outside, flagged = [], [], [], [], []
    for (scores, obs, valid), ticks in zip(traces, log.tick_ns, strict=True):
        keep = valid.copy()
        keep[: cal.config.warmup_steps] = False
        flagged.append(cal.episode_risk(scores, obs, valid) > 1.0)
        times.append(log.seconds(ticks[keep]))
        s = scores[keep].astype(np.float64)
        rel.append((s - cal.local_base) / (cal.local_thr - cal.local_base))
        excess.append(s - cal.local_base)
        rng = cal.risks(s, obs[keep].astype(np.float64))[2]
        outside.append(rng > 1.0)
    t = np.concatenate(times)
    r, x, out = np.concatenate(rel), np.concatenate(excess), np.concatenate(outside)
    flags = np.concatenate(flagged)
    groups = _groups(ckpt)
    edges = np.arange(0.0, max(float(t.max(initial=0.0)), 0.0) + window_s, window_s)
    which = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(edges) - 1)
    used = np.unique(which)
    out_groups = {}
    # what was scored: after --start/--end, without gaps and each segment's warm-up
    scored_s = float(t.size * log.episodes.dt)
    trend_ok = scored_s >= min_trend_s and len(used) >= 2
    for g, idx in groups.items():
        gr, gx = r[:, idx].mean(axis=1), x[:, idx].mean(axis=1)
        go = out[:, idx].any(axis=1)
        w_rel = [float(gr[which == k].mean()) for k in used]
        w_exc = [float(gx[which == k].mean()) for k in used]
        w_out = [float(go[which == k].mean()) for k in used]
        mid = [float(edges[k] + window_s / 2) for k in used]
        recent = slice(len(w_rel) - max(1, len(w_rel) // 3), None)
        slope = float(np.polyfit(mid, w_rel, 1)[0] * 3600.0) if trend_ok else None
        out_groups[g] = {
            "dims": len(idx),
            "window_mid_s": mid,
            "relative": w_rel,
            "excess_nll": w_exc,
            "out_of_range_windows": w_out,
            "mean_relative": float(gr.mean()),
            "last_relative": w_rel[-1],
            "out_of_range": float(go.mean()),
            "trend_per_hour": slope,
            "recent_relative": float(np.mean(w_rel[recent])),
            "recent_out_of_range": float(np.mean(w_out[recent])),
            "drifting": bool(
                np.mean(w_rel[recent]) > drift_level or np.mean(w_out[recent]) > range_level
            ),
        }
    return {
        "source": log.episodes.source,
        "window_s": window_s,
        "drift_level": drift_level,
        "range_level": range_level,
        "range_gate": bool(cal.config.use_range),
        "scored_steps": int(t.size),
        "scored_s": scored_s,
        "first_s": float(t.min()) if t.size else None,
        "last_s": float(t.max()) if t.size else None,
        "span_s": log.span_s,
        "anomalous_fraction": float(flags.mean()) if flags.size else 0.0,
        "out_of_range_fraction": float(out.any(axis=1).mean()) if out.size else 0.0,
        "trend_note": None
        if trend_ok
        else f"no trend per hour: {duration(scored_s)} of scored log is under "
        f"{duration(min_trend_s)}",
        "groups": out_groups,
        "drifting_groups": [g for g, v in out_groups.items() if v["drifting"]],
    }


def write_drift(report: dict[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``drift.json`` and, when matplotlib is installed, ``drift.png`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "drift.json"]
    paths[0].write_text(json.dumps(report, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the figure is optional (report extra); the JSON has everything
        return paths
    fig, ax = plt.subplots(figsize=(8, 4))
    for g, v in report["groups"].items():
        ax.plot(v["window_mid_s"], v["relative"], marker="o", ms=3, label=g)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="alarm threshold")
    ax.axhline(report["drift_level"], color="grey", ls=":", lw=1, label="drift level")
    ax.set_xlabel("log time (s)")
    ax.set_ylabel("score relative to calibration\n(0 median, 1 threshold)")
    ax.set_title(f"drift per body part, {report['window_s']:g} s windows")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "drift.png", dpi=110)
    plt.close(fig)
    paths.append(out / "drift.png")
    return paths
