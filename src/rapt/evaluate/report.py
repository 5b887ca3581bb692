"""Evaluate a calibrated checkpoint on labelled episodes."""

from __future__ import annotations

from typing import Any

import numpy as np

from rapt.calibrate.gates import Calibration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.evaluate.metrics import auroc, confusion, detection_delay, safety_score
from rapt.monitor.scorer import Scorer


def staleness_flags(episodes: Episodes, staleness: dict[str, Any]) -> list[np.ndarray]:
    """(T_i,) bool per episode: the steps a fitted staleness guard (``Calibration.staleness``)
    flags, each episode streamed from a reset (:class:`rapt.monitor.staleness.StalenessGuard`)."""
    from rapt.monitor.staleness import StalenessGuard

    guard = StalenessGuard.from_dict(staleness)
    return [guard.flags(o) for o in episodes.obs]


def with_staleness(streams: list[dict[str, np.ndarray]],
                   flags: list[np.ndarray]) -> list[dict[str, np.ndarray]]:  # fmt: skip
    """``streams`` (of :meth:`Calibration.stream`) with the staleness guard's ``flags`` folded in,
    as the streaming :class:`~rapt.monitor.monitor.Monitor` runs it by default: a ``staleness``
    risk per step (2 where a channel is frozen, else 0) in ``risk``; the gates' own risk stays
    as ``gate_risk``. Updated in place and returned."""
    for s, flag in zip(streams, flags):
        s["staleness"] = np.where(flag[: len(s["risk"])], 2.0, 0.0)
        s["gate_risk"] = s["risk"]
        s["risk"] = np.where(s["staleness"] > 0, np.maximum(s["risk"], 2.0), s["risk"])
    return streams


def episode_streams(ckpt: Checkpoint, episodes: Episodes,
                    staleness: bool = True) -> list[dict[str, np.ndarray]]:  # fmt: skip
    """Per-step risk and per-gate risks of each episode, as the streaming monitor computes them:
    with the staleness guard wherever the calibration has it (``staleness=False``: gates only)."""
    cal = ckpt.require_calibration()
    streams = cal.stream(Scorer(ckpt).score_episodes(episodes))
    if staleness and cal.staleness is not None:
        with_staleness(streams, staleness_flags(episodes, cal.staleness))
    return streams


def episode_risks(ckpt: Checkpoint, episodes: Episodes) -> list[np.ndarray]:
    """Risk per step (T_i,) for each episode, as the streaming monitor computes it."""
    return [r["risk"] for r in episode_streams(ckpt, episodes)]


def deployment_metrics(
    streams: list[dict[str, np.ndarray]], episodes: Episodes, cal: Calibration
) -> dict[str, Any]:
    """What a robot team lives by: false alarms per hour of nominal operation (alarm events,
    alarms closer than ``event_gap_s`` merged; exact Poisson bound) and the faults caught after
    their onset, over all faulted episodes and over those the robot survived."""
    from rapt.calibrate.alarms import count_alarms, deciding_gate

    dt, labels = episodes.dt, episodes.labels
    nom = [i for i in range(len(episodes)) if labels[i] == 0]
    rate = count_alarms([streams[i] for i in nom], dt, cal.config.event_gap_s,
                        cal.config.confidence)  # fmt: skip
    fau = [i for i in range(len(episodes)) if labels[i] == 1]
    onset = lambda i: max(int(episodes.onsets[i]), 0)  # noqa: E731
    caught = {i: bool((streams[i]["risk"][onset(i):] > 1.0).any()) for i in fau}
    early = sum(bool((streams[i]["risk"][: onset(i)] > 1.0).any()) for i in fau)
    survived = [i for i in fau if not episodes.meta[i].get("fell", False)]
    first_gate: dict[str, int] = {}
    for i in fau:
        r = streams[i]
        hit = np.flatnonzero(r["risk"][onset(i):] > 1.0)
        if hit.size:
            t = onset(i) + int(hit[0])
            g = deciding_gate(r, t)
            first_gate[g] = first_gate.get(g, 0) + 1
    per_fault: dict[str, dict[str, float]] = {}
    for f in sorted({episodes.faults[i] for i in fau}):
        idx = [i for i in fau if episodes.faults[i] == f]
        per_fault[f] = {"episodes": len(idx), "caught": float(np.mean([caught[i] for i in idx]))}
    return {
        "nominal_hours": rate.hours,
        "false_alarm_events": rate.events,
        "false_alarms_per_hour": rate.per_hour,
        "false_alarms_per_hour_upper": rate.upper_bound if rate.hours > 0 else None,
        "nominal_episodes_alarmed": rate.episodes_alarmed,
        "false_alarms_by_gate": rate.events_by_gate,
        "faulted": len(fau),
        "caught_after_onset": float(np.mean(list(caught.values()))) if fau else float("nan"),
        "survived": len(survived),
        "caught_survived": float(np.mean([caught[i] for i in survived])) if survived else float("nan"),
        "alarmed_before_onset": int(early),
        "first_gate_on_faults": first_gate,
        "per_fault_caught": per_fault,
    }


def evaluate(ckpt: Checkpoint, episodes: Episodes, fpr: float = 0.005) -> dict[str, Any]:
    """Step and episode AUROC, Safety Score, detection delay, confusion at the calibrated point,
    and the deployment figures of :func:`deployment_metrics`."""
    cal = ckpt.require_calibration()
    streams = episode_streams(ckpt, episodes)
    risks = [r["risk"] for r in streams]
    peak = np.array([r.max() for r in risks])
    labels = episodes.labels
    steps = np.concatenate(risks)
    step_labels = np.concatenate(episodes.step_label_arrays())
    alarms = [r > 1.0 for r in risks]
    per_fault = {}
    for f in sorted(set(episodes.faults) - {"none"}):
        idx = [i for i, x in enumerate(episodes.faults) if x == f]
        per_fault[f] = {"episodes": len(idx), "tpr": float(np.mean([alarms[i].any() for i in idx]))}
    return {
        "episodes": len(episodes),
        "nominal": int((labels == 0).sum()),
        "anomalous": int((labels == 1).sum()),
        "episode_auroc": auroc(labels, peak),
        "step_auroc": auroc(step_labels, steps),
        "safety_score": safety_score(labels, peak, fpr),
        "operating_point": confusion(labels, peak > 1.0),
        "detection_delay": detection_delay(alarms, labels, episodes.onsets, episodes.dt),
        "per_fault": per_fault,
        "deployment": deployment_metrics(streams, episodes, cal),
    }
