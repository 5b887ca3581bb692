"""What the monitor says about one step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Verdict:
    """The monitor's decision for one observation.

    ``risk`` is continuous with 1.0 at the decision boundary; ``gates`` holds each gate's risk on
    the same scale. A step with bad input (``data_quality`` set) is always an anomaly.
    """

    t: int
    """Steps since the last reset."""
    is_anomaly: bool
    risk: float
    gates: dict[str, float]
    """Risk of the ``local``, ``global``, ``range`` and ``cusum`` gates (the scale of ``risk``)."""
    triggered: tuple[str, ...]
    """Names of the dimensions whose local, range or CUSUM gate fired."""
    scores: np.ndarray
    """(D,) per-dimension NLL l_{t,i}."""
    warmup: bool = False
    """True while the model gates are masked after a reset."""
    data_quality: str | None = None
    """Why the input could not be scored (NaN, Inf, wrong length), else None."""
    prediction: np.ndarray | None = None
    """(D,) the model's predicted mean of the next observation, physical units (forward dynamics,
    once a prediction exists; None for reconstruction models). See ``Monitor.predict_next``."""

    @property
    def gate(self) -> str | None:
        """The gate with the highest risk when the step is an anomaly."""
        if self.data_quality is not None:
            return "data_quality"
        if not self.is_anomaly:
            return None
        return max(self.gates, key=self.gates.__getitem__)
