"""Calibration: thresholds fitted on nominal scores, refittable without retraining."""

from rapt.calibrate.gates import GATES, Calibration, GateConfig, fit_calibration

__all__ = ["GATES", "Calibration", "GateConfig", "fit_calibration"]
