"""Detection metrics: AUROC, Safety Score (TPR at a fixed episode FPR), delay, confusion counts.

Scores follow one sign everywhere: higher means more anomalous.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.metrics import roc_auc_score


def auroc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve; NaN when only one class is present."""
    labels = np.asarray(labels)
    if labels.min() == labels.max():
        return float("nan")
    s = np.nan_to_num(np.asarray(scores, float), nan=np.inf, posinf=1e300, neginf=-1e300)
    return float(roc_auc_score(labels, s))


def safety_score(labels: np.ndarray, scores: np.ndarray, fpr: float = 0.005) -> dict[str, float]:
    """TPR at the threshold that keeps the nominal false-positive rate at or below ``fpr``.

    The threshold is the smallest value that at most ``floor(fpr * n_nominal)`` nominal episodes
    exceed, so the result never benefits from test labels beyond that constraint. ``resolution``
    is 1 / n_nominal: with fewer than 1 / fpr nominal episodes, the constraint means zero
    false positives.
    """
    labels, scores = np.asarray(labels), np.nan_to_num(np.asarray(scores, float), nan=np.inf)
    nom, anom = np.sort(scores[labels == 0])[::-1], scores[labels == 1]
    if nom.size == 0 or anom.size == 0:
        return {"tpr": float("nan"), "threshold": float("nan"), "fpr": float("nan"), "resolution": float("nan")}
    allowed = int(np.floor(fpr * nom.size))
    thr = nom[min(allowed, nom.size - 1)]
    return {
        "tpr": float((anom > thr).mean()),
        "threshold": float(thr),
        "fpr": float((nom > thr).mean()),
        "resolution": 1.0 / nom.size,
    }


def detection_delay(
    alarms: list[np.ndarray], labels: np.ndarray, onsets: np.ndarray, dt: float
) -> dict[str, Any]:
    """Delay from fault onset to the first alarm at or after it (the paper's PADD), in seconds.

    Anomalous episodes with an unknown onset (-1) are counted but excluded from the delay
    statistics; an alarm before the onset is an early (false) alarm and is counted separately.
    """
    delays, early, missed, unknown = [], 0, 0, 0
    for a, lab, t0 in zip(alarms, labels, onsets):
        if lab != 1:
            continue
        if t0 < 0:
            unknown += 1
            continue
        hits = np.flatnonzero(a)
        if hits.size and hits[0] < t0:
            early += 1
        after = hits[hits >= t0]
        if after.size:
            delays.append((after[0] - t0) * dt)
        else:
            missed += 1
    d = np.asarray(delays)
    return {
        "n_detected": int(d.size),
        "n_missed": missed,
        "n_early_alarm": early,
        "n_unknown_onset": unknown,
        "mean_s": float(d.mean()) if d.size else float("nan"),
        "median_s": float(np.median(d)) if d.size else float("nan"),
        "p90_s": float(np.percentile(d, 90)) if d.size else float("nan"),
    }


def confusion(labels: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    """Episode-level TP/FN/TN/FP with TPR and FPR."""
    labels, predicted = np.asarray(labels).astype(bool), np.asarray(predicted).astype(bool)
    tp, fn = int((labels & predicted).sum()), int((labels & ~predicted).sum())
    tn, fp = int((~labels & ~predicted).sum()), int((~labels & predicted).sum())
    return {
        "tp": tp, "fn": fn, "tn": tn, "fp": fp,
        "tpr": tp / (tp + fn) if tp + fn else float("nan"),
        "fpr": fp / (fp + tn) if fp + tn else float("nan"),
    }
