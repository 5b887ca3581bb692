"""Evaluate a calibrated checkpoint on labelled episodes."""

from __future__ import annotations

from typing import Any

import numpy as np

from rapt.calibrate.gates import Calibration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.errors import NotFittedError
from rapt.evaluate.metrics import auroc, confusion, detection_delay, safety_score
from rapt.monitor.scorer import Scorer


def episode_risks(ckpt: Checkpoint, episodes: Episodes) -> list[np.ndarray]:
    """Risk per step (T_i,) for each episode, as the streaming monitor computes it."""
    if ckpt.calibration is None:
        raise NotFittedError("checkpoint is not calibrated; run 'rapt calibrate' first")
    cal = Calibration.from_dict(ckpt.calibration)
    return [cal.episode_risk(*trace) for trace in Scorer(ckpt).score_episodes(episodes)]


def evaluate(ckpt: Checkpoint, episodes: Episodes, fpr: float = 0.005) -> dict[str, Any]:
    """Step and episode AUROC, Safety Score, detection delay, confusion at the calibrated point."""
    risks = episode_risks(ckpt, episodes)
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
    }
