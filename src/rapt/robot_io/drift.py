"""Drift report: how far a deployment's scores sit from the calibration, over time and per body part.

For every scored step and dimension the normalised score is ``(l_ti - base_i) / (thr_i - base_i)``
with the calibration's median ``base`` and local threshold ``thr``: 0 is typical of the
(simulation) calibration data, 1 is the alarm threshold. Per body part (legs, waist, arms, imu,
command, actions; from the dimension names) and per body part and signal kind (``legs/position``,
``arms/velocity``, ...) the report gives the mean of this over the group's
dimensions in consecutive windows of ``window_s`` seconds, the excess NLL over the median in nats,
and a least-squares trend per hour. A group whose last third of windows averages above
``drift_level`` (default 0.3) is flagged as drifting, even when no single step alarms.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from rapt.calibrate.gates import Calibration
from rapt.checkpoint import Checkpoint
from rapt.errors import NotFittedError
from rapt.explain.groups import body_part, signal_kind
from rapt.monitor.scorer import Scorer
from rapt.robot_io.resample import NS, Resampled


def drift_report(
    ckpt: Checkpoint, log: Resampled, window_s: float = 10.0, drift_level: float = 0.3
) -> dict[str, Any]:
    """Windowed per-group drift of ``log`` relative to the checkpoint's calibration."""
    if ckpt.calibration is None:
        raise NotFittedError("checkpoint is not calibrated; run 'rapt calibrate' first")
    cal = Calibration.from_dict(ckpt.calibration)
    traces = Scorer(ckpt).score_episodes(log.episodes)
    times, rel, excess = [], [], []
    for (scores, _obs, valid), ticks in zip(traces, log.tick_ns, strict=True):
        keep = valid.copy()
        keep[: cal.config.warmup_steps] = False
        times.append((ticks[keep] - log.t0_ns) / NS)
        s = scores[keep].astype(np.float64)
        rel.append((s - cal.local_base) / (cal.local_thr - cal.local_base))
        excess.append(s - cal.local_base)
    t = np.concatenate(times)
    r, x = np.concatenate(rel), np.concatenate(excess)
    groups: dict[str, list[int]] = {}
    for i, n in enumerate(ckpt.dim_names):
        groups.setdefault(body_part(n), []).append(i)
        # finer groups, e.g. legs/position: a drift in a few sensors is not averaged away
        groups.setdefault(f"{body_part(n)}/{signal_kind(n)}", []).append(i)
    edges = np.arange(0.0, max(float(t.max(initial=0.0)), 0.0) + window_s, window_s)
    which = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(edges) - 1)
    used = np.unique(which)
    out_groups = {}
    for g, idx in groups.items():
        gr, gx = r[:, idx].mean(axis=1), x[:, idx].mean(axis=1)
        w_rel = [float(gr[which == k].mean()) for k in used]
        w_exc = [float(gx[which == k].mean()) for k in used]
        mid = [float(edges[k] + window_s / 2) for k in used]
        slope = float(np.polyfit(mid, w_rel, 1)[0] * 3600.0) if len(used) >= 2 else 0.0
        out_groups[g] = {
            "dims": len(idx),
            "window_mid_s": mid,
            "relative": w_rel,
            "excess_nll": w_exc,
            "mean_relative": float(gr.mean()),
            "last_relative": w_rel[-1],
            "trend_per_hour": slope,
            "recent_relative": float(np.mean(w_rel[-max(1, len(w_rel) // 3) :])),
            "drifting": bool(np.mean(w_rel[-max(1, len(w_rel) // 3) :]) > drift_level),
        }
    return {
        "source": log.episodes.source,
        "window_s": window_s,
        "drift_level": drift_level,
        "scored_steps": int(t.size),
        "span_s": log.span_s,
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
