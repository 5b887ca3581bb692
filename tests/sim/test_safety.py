"""The monitor in the loop of the G1: an alarm triggers the chosen safety response."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.sim import NO_RANDOMIZATION
from rapt.sim.safety import MonitorInTheLoop

pytestmark = pytest.mark.slow


class _AlarmAt:
    """A stand-in monitor that alarms from a given step on."""

    def __init__(self, step):
        self.step_at, self.t = step, 0

    def reset(self):
        self.t = 0

    def step(self, obs, action):
        self.t += 1
        return type("V", (), {"is_anomaly": self.t > self.step_at})()


def test_alarm_makes_the_robot_hold_its_default_pose(walker):
    """After the alarm the applied actions are zero (default pose) and damping is raised."""
    guard = MonitorInTheLoop(_AlarmAt(50), walker, response="hold")
    kd = walker.policy.kd.copy()
    rec = walker.run(3, 3.0, randomization=NO_RANDOMIZATION, on_step=guard)
    assert guard.alarm_step == 50
    assert np.abs(rec.actions[:50]).sum() > 0 and np.all(rec.actions[50:] == 0)
    np.testing.assert_allclose(walker.kd, kd * 3.0)


def test_stand_response_commands_zero_velocity_and_keeps_balance(walker):
    """After the alarm the recorded command is zero and the policy keeps the robot up."""
    guard = MonitorInTheLoop(_AlarmAt(50), walker, response="stand")
    rec = walker.run(4, 4.0, randomization=NO_RANDOMIZATION, on_step=guard)
    cmd = rec.obs[:, 6:9]  # cmd_vx, cmd_vy, cmd_yaw
    assert np.all(cmd[51:] == 0) and rec.fall_step < 0


def test_stop_response_ends_the_episode_at_the_alarm(walker):
    guard = MonitorInTheLoop(_AlarmAt(20), walker, response="stop")
    rec = walker.run(3, 3.0, on_step=guard)
    assert len(rec.obs) == 20
