"""A gymnasium wrapper that runs the monitor on every step of any environment.

    env = RaptMonitorWrapper(gym.make(...), Monitor.from_checkpoint("monitor/"),
                             observation_fn=lambda obs, info: obs[:96], terminate_on_alarm=True)

``info["rapt"]`` holds the :class:`~rapt.monitor.Verdict`. For a reconstruction monitor it judges
the observation the environment just returned. A forward-dynamics monitor needs the action taken
after an observation, so its verdict at ``step(a_t)`` judges ``o_t`` (the observation ``a_t`` was
chosen from), one step behind.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from rapt._deps import require
from rapt.monitor import Monitor, Verdict

gym = require("gymnasium", extra="gym", purpose="the gymnasium wrapper")


class RaptMonitorWrapper(gym.Wrapper):
    """Runs ``monitor`` on every step; optional termination or a callback on alarm.

    Args:
        env: any gymnasium environment.
        monitor: a calibrated :class:`~rapt.monitor.Monitor`.
        observation_fn: ``(obs, info) -> (D,)`` the monitored vector (default: ``obs`` itself).
        action_fn: ``action -> (A,)`` for forward-dynamics monitors (default: the action).
        terminate_on_alarm: end the episode (``terminated=True``) when the monitor alarms.
        on_alarm: ``callback(verdict, env)`` called on every alarming step (a safety response).
    """

    def __init__(self, env, monitor: Monitor, observation_fn: Callable[[Any, dict], Any] | None = None,
                 action_fn: Callable[[Any], Any] | None = None, terminate_on_alarm: bool = False,
                 on_alarm: Callable[[Verdict, Any], None] | None = None) -> None:
        super().__init__(env)
        self.monitor = monitor
        self.observation_fn = observation_fn or (lambda obs, info: obs)
        self.action_fn = action_fn or (lambda a: a)
        self.terminate_on_alarm = terminate_on_alarm
        self.on_alarm = on_alarm
        self._dynamics = monitor._batch.scorer.dynamics
        self._last: np.ndarray | None = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.monitor.reset()
        mon_obs = np.asarray(self.observation_fn(obs, info), np.float32)
        if self._dynamics:
            self._last = mon_obs
        else:
            info["rapt"] = self.monitor.step(mon_obs)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        mon_obs = np.asarray(self.observation_fn(obs, info), np.float32)
        if self._dynamics:
            verdict = self.monitor.step(self._last, np.asarray(self.action_fn(action), np.float32))
            self._last = mon_obs
        else:
            verdict = self.monitor.step(mon_obs)
        info["rapt"] = verdict
        if verdict.is_anomaly:
            if self.on_alarm is not None:
                self.on_alarm(verdict, self.env)
            if self.terminate_on_alarm:
                terminated = True
        return obs, reward, terminated, truncated, info
