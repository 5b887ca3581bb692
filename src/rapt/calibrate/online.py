"""Guarded online adaptation: keep refitting the deployment adaptation on runs that showed no
evidence of a fault.

:func:`rapt.calibrate.adapt.adapt_calibration` matches the deployment's score quantiles on the
first minutes of nominal deployment data. Minutes show little of a deployment's upper tail, so
the adapted gates may still be narrow where the robot's later operation is wider. Online
adaptation adds each later run to the adaptation data, but only a run that gave no evidence
under the calibration in force: no alarm, and the evidence-accumulation (CUSUM) gate's peak risk
below :attr:`OnlineConfig.max_cusum`. A run with evidence building up leaves the adaptation
frozen, so that a slow fault is not absorbed as the new nominal. A fault too slow to raise even that
much evidence within a run is absorbed: what that costs is measured by ``rapt bench
false-alarms`` (docs/bench.md). The refit is the same inflation-only map as the offline
adaptation (never more sensitive than the simulation calibration), on all accepted data, every
:attr:`OnlineConfig.refit_every` accepted runs.

Between runs::

    online = OnlineAdaptation(sim_calibration, first_minutes_traces, dt=0.02)
    for run in deployment:                      # (scores, obs, valid) of each finished run
        online.offer(run)
        monitor = Monitor(BatchMonitor(scorer, online.calibration))   # for the next run
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rapt.calibrate.adapt import adapt_calibration
from rapt.calibrate.gates import Calibration, Trace
from rapt.errors import ConfigError, DataError


@dataclass(frozen=True)
class OnlineConfig:
    """Which runs the online adaptation takes, and how often it refits."""

    max_cusum: float = 0.5
    """A run is taken only if it raised no alarm and its CUSUM gate's peak risk (1 is the alarm
    boundary) stayed below this, under the calibration in force."""
    refit_every: int = 5
    """Accepted runs between refits."""

    def __post_init__(self) -> None:
        if not (0.0 < self.max_cusum <= 1.0):
            raise ConfigError(f"OnlineConfig.max_cusum={self.max_cusum}; must be in (0, 1], e.g. "
                              "0.5 (half way to the alarm boundary)")  # fmt: skip
        if self.refit_every < 1:
            raise ConfigError(f"OnlineConfig.refit_every={self.refit_every}; must be >= 1")


class OnlineAdaptation:
    """The adaptation of a simulation calibration, refitted as quiet deployment runs arrive.

    Args:
        simulation: the simulation calibration (``per_hour`` mode, with its score quantiles).
        deployment: the first nominal deployment runs (traces scored by the same model), the
            offline adaptation's data.
        dt: control period (s).
    """

    def __init__(self, simulation: Calibration, deployment: list[Trace],
                 config: OnlineConfig | None = None, dt: float = 0.02) -> None:  # fmt: skip
        if not deployment:
            raise DataError("online adaptation starts from nominal deployment data; give the "
                            "first minutes of nominal runs")  # fmt: skip
        self.cfg = config or OnlineConfig()
        self.simulation, self.dt = simulation, float(dt)
        self._pool: list[Trace] = list(deployment)
        self.calibration = adapt_calibration(simulation, self._pool, dt=self.dt)
        """The calibration in force (replaced at each refit)."""
        self.accepted = 0
        self.refused = 0
        self.refits = 0
        self._pending = 0

    def quiet(self, stream: dict[str, np.ndarray]) -> bool:
        """Whether a run's stream (:meth:`Calibration.stream`) shows no evidence of a fault."""
        risk = np.asarray(stream["risk"], np.float64)
        cusum = np.asarray(stream.get("cusum", np.zeros(0)), np.float64)
        peak = float(np.max(risk)) if risk.size else 0.0
        evidence = float(np.max(cusum)) if cusum.size else 0.0
        return math.isfinite(peak) and peak <= 1.0 and evidence < self.cfg.max_cusum

    def offer(self, trace: Trace, stream: dict[str, np.ndarray] | None = None) -> bool:
        """Offer a finished run; returns True when it was taken. ``stream``: its stream under
        :attr:`calibration` when the caller has it already (else it is computed)."""
        if stream is None:
            stream = self.calibration.stream([trace])[0]
        if not self.quiet(stream):
            self.refused += 1
            return False
        self._pool.append(trace)
        self.accepted += 1
        self._pending += 1
        if self._pending >= self.cfg.refit_every:
            self.calibration = adapt_calibration(self.simulation, self._pool, dt=self.dt)
            self.refits += 1
            self._pending = 0
        return True

    def summary(self) -> dict[str, Any]:
        a = self.calibration.report.adaptation or {}
        return {"accepted_runs": self.accepted, "refused_runs": self.refused,
                "refits": self.refits, "minutes": a.get("minutes"),
                "inflated_dims": a.get("inflated_dims"), "max_inflation": a.get("max_inflation")}  # fmt: skip


__all__ = ["OnlineAdaptation", "OnlineConfig"]
