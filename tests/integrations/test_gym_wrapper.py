"""The gymnasium wrapper puts the monitor's verdict in info and can stop the episode on alarm."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from rapt.integrations.gym import RaptMonitorWrapper  # noqa: E402
from rapt.monitor import Monitor  # noqa: E402


class ReplayEnv(gym.Env):
    """Plays back a recorded episode: observation t is obs[t], whatever the action."""

    def __init__(self, episode):
        self.ep = episode
        d = episode.obs.shape[1]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (d,), np.float32)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (episode.actions.shape[1],), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.ep.obs[0], {}

    def step(self, action):
        self.t += 1
        return self.ep.obs[self.t], 0.0, False, self.t >= self.ep.length - 1, {}


@pytest.mark.parametrize("which", ["recon_dir", "dynamics_dir"])
def test_wrapper_verdicts_equal_streaming_the_monitor(request, which, test_set):
    path = request.getfixturevalue(which)
    ep = test_set[47]
    env = RaptMonitorWrapper(ReplayEnv(ep), Monitor.from_checkpoint(path))
    _, info = env.reset()
    risks = [info["rapt"].risk] if "rapt" in info else []
    for t in range(100):
        _, _, _, _, info = env.step(ep.actions[t])
        risks.append(info["rapt"].risk)
    ref = Monitor.from_checkpoint(path)
    expected = [ref.step(ep.obs[t], ep.actions[t]).risk for t in range(len(risks))]
    np.testing.assert_allclose(risks, expected, rtol=1e-5, atol=1e-6)


def test_wrapper_terminates_and_calls_back_on_alarm(dynamics_dir, test_set):
    """On a faulted episode the episode ends at the first alarm and the safety callback runs."""
    i = next(i for i in range(40, 80) if test_set.faults[i] == "bias")
    ep = test_set[i]
    calls = []
    env = RaptMonitorWrapper(ReplayEnv(ep), Monitor.from_checkpoint(dynamics_dir),
                             terminate_on_alarm=True, on_alarm=lambda v, e: calls.append(v.t))
    env.reset()
    for t in range(ep.length - 1):
        _, _, terminated, truncated, info = env.step(ep.actions[t])
        if terminated or truncated:
            break
    assert terminated and info["rapt"].is_anomaly and calls == [info["rapt"].t]
