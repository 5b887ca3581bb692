"""Metrics computed by hand on small cases."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.evaluate.metrics import auroc, confusion, detection_delay, safety_score


def test_safety_score_keeps_fpr_under_the_limit():
    labels = np.r_[np.zeros(200), np.ones(10)]
    scores = np.r_[np.arange(200.0), np.array([250, 199.5, 198.5, 0, 0, 0, 0, 0, 0, 300.0])]
    ss = safety_score(labels, scores, fpr=0.005)  # one nominal episode may exceed
    assert ss["threshold"] == 198.0 and ss["fpr"] == 0.005
    assert ss["tpr"] == pytest.approx(4 / 10)


def test_safety_score_with_few_nominals_means_zero_false_positives():
    ss = safety_score(np.r_[np.zeros(10), np.ones(2)], np.r_[np.arange(10.0), 9.5, 3.0])
    assert ss["fpr"] == 0.0 and ss["tpr"] == 0.5 and ss["resolution"] == 0.1


def test_detection_delay_handles_unknown_onsets_and_early_alarms():
    alarms = [np.array([0, 0, 0, 1, 1]), np.array([1, 0, 0, 0, 0]), np.array([0, 0, 1, 0, 0]),
              np.array([0, 0, 0, 0, 0])]
    d = detection_delay([a.astype(bool) for a in alarms], np.array([1, 1, 1, 1]),
                        np.array([1, 2, -1, 0]), dt=0.02)
    assert d["n_detected"] == 1 and d["median_s"] == pytest.approx(0.04)
    assert d["n_early_alarm"] == 1 and d["n_unknown_onset"] == 1 and d["n_missed"] == 2


def test_auroc_and_confusion():
    assert auroc([0, 0, 1, 1], [0.1, 0.2, 0.3, 0.05]) == pytest.approx(0.5)
    assert np.isnan(auroc([0, 0], [1, 2]))
    c = confusion([0, 0, 1, 1], [0, 1, 1, 0])
    assert (c["tp"], c["fn"], c["tn"], c["fp"]) == (1, 1, 1, 1)
