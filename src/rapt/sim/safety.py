"""The monitor in the loop of the G1 simulator, with a safety response on alarm.

    sim = Simulator("velocity", "ppo")
    guard = MonitorInTheLoop(Monitor.from_checkpoint("monitor/"), sim, response="stand")
    record = sim.run(seed, 20.0, fault="friction", on_step=guard)

Responses (chosen once the monitor alarms; the alarm latches for the rest of the episode):

* ``stand`` (velocity task): keep the policy in control but command zero velocity, so it stops
  walking and balances in place.
* ``hold``: stop following the policy and hold the default pose, with the PD damping raised
  ``damping_gain`` times. Mid-stride this often fells a walking G1 (the default pose is not a
  balance controller); it suits a robot that is standing or supported.
* ``stop``: end the episode at the alarm (an emergency stop; the record ends there).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from rapt.errors import ConfigError
from rapt.monitor import Monitor
from rapt.sim.rollout import HookResponse, Simulator, StepInfo

RESPONSES = ("stand", "hold", "stop")


class MonitorInTheLoop:
    """``on_step`` hook: steps the monitor on every control step, responds on the first alarm."""

    def __init__(self, monitor: Monitor, sim: Simulator, response: Literal["stand", "hold", "stop"] = "stand",
                 damping_gain: float = 3.0) -> None:
        if response not in RESPONSES:
            raise ConfigError(f"response={response!r}; choose one of {RESPONSES}")
        self.monitor, self.sim, self.response, self.damping_gain = monitor, sim, response, damping_gain
        self.alarm_step: int | None = None
        self.verdict = None

    def __call__(self, info: StepInfo) -> HookResponse | None:
        if info.t == 0:
            self.monitor.reset()
            self.alarm_step, self.verdict = None, None
        if self.alarm_step is None:
            v = self.monitor.step(info.obs, info.action)
            if v.is_anomaly:
                self.alarm_step, self.verdict = info.t, v
                if self.response == "hold":
                    self.sim.kd = self.sim.kd * self.damping_gain
        if self.alarm_step is None:
            return None
        if self.response == "stand":
            self.sim.policy.command = np.zeros(3)  # also undoes a command resampled this step
            return None
        if self.response == "stop":
            return HookResponse(stop=True)
        return HookResponse(action=np.zeros_like(info.action))  # q* = default pose
