"""A monitor trained on nominal episodes of a small system separates faulted episodes."""

from __future__ import annotations

from rapt.evaluate.report import evaluate


def test_trained_monitor_flags_injected_faults(dynamics_ckpt, test_set):
    """Sensor bias, frozen channel, scaling and gain loss: episode AUROC above 0.9."""
    result = evaluate(dynamics_ckpt, test_set)
    assert result["episode_auroc"] > 0.9, result
    assert result["safety_score"]["tpr"] > 0.5
    for fault in ("bias", "freeze", "scale"):
        assert result["per_fault"][fault]["tpr"] >= 0.6, (fault, result["per_fault"])
