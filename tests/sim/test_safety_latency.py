"""Observation latency in the loop of the G1: the replayed readings name the cause at its onset,
before any model alarm, and the response by cause takes over at once."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rapt.sim.safety import MonitorInTheLoop
from rapt.sim.sensors import monitor_names

pytestmark = pytest.mark.slow


class _Silent:
    """A stand-in monitor that never alarms: whatever the guard does comes from the readings."""

    def __init__(self):
        self.dim_names = monitor_names("velocity")
        d = len(self.dim_names)
        self.calibration = SimpleNamespace(range_lo=np.full(d, -50.0), range_hi=np.full(d, 50.0),
                                           staleness=None)  # fmt: skip

    def reset(self):
        pass

    def predict_next(self, out=None):
        return None

    def prediction_std(self, out=None):
        return None

    def step(self, obs, action):
        return SimpleNamespace(is_anomaly=False, triggered=())


@pytest.mark.parametrize("seed", [7731, 7732])
def test_latency_is_named_at_its_onset_and_the_response_by_cause_stands(walker, seed):
    guard = MonitorInTheLoop(_Silent(), walker, response="auto")
    rec = walker.run(seed, 4.0, fault="obs_latency", onset=100, on_step=guard)
    lag = rec.meta["fault_params"]["steps"]
    assert guard.latency_step == 100 and guard.latency.lag == lag
    assert guard.cause[0] == "latency" and f"{lag} step(s) late" in guard.cause[1][0]
    assert guard.mode == "stand" and guard.alarm_step is None


def test_a_nominal_walk_and_a_frozen_joint_are_not_latency(walker):
    guard = MonitorInTheLoop(_Silent(), walker, response="auto")
    walker.run(7733, 4.0, on_step=guard)
    assert guard.latency_step is None and guard.mode is None
    walker.run(7734, 4.0, fault="frozen_sensor", onset=100, on_step=guard)
    assert guard.latency_step is None and (guard.cause is None or guard.cause[0] != "latency")
