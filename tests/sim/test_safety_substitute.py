"""The ``substitute`` response in the loop of the G1: a frozen IMU is replaced for the policy."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rapt.sim.safety import MonitorInTheLoop
from rapt.sim.sensors import monitor_names, monitor_obs, read_true

pytestmark = pytest.mark.slow


class _Oracle:
    """A stand-in forward-dynamics monitor that predicts the true next reading and never alarms:
    the test isolates the loop (flagging, the policy input rebuilt from the prediction)."""

    def __init__(self, sim, staleness):
        self.sim, self.dim_names = sim, monitor_names("velocity")
        d = len(self.dim_names)
        self.calibration = SimpleNamespace(range_lo=np.full(d, -50.0), range_hi=np.full(d, 50.0),
                                           staleness=staleness)  # fmt: skip
        self.last = np.zeros(29)
        self.seen: list[np.ndarray] = []

    def reset(self):
        self.last = np.zeros(29)
        self.seen = []

    def predict_next(self, out=None):
        true = read_true(self.sim.g1, self.sim.data)
        return monitor_obs(true, self.sim.policy.command.copy(), self.last)

    def prediction_std(self, out=None):
        return np.full(len(self.dim_names), 1e-3, np.float32)

    def step(self, obs, action):
        self.seen.append(np.array(obs))
        self.last = np.asarray(action, float)
        return SimpleNamespace(is_anomaly=False, triggered=())


@pytest.fixture(scope="module")
def staleness(walker):
    from rapt.data import Episodes
    from rapt.monitor.staleness import StalenessGuard

    recs = [walker.run(s, 6.0) for s in (11, 12)]
    eps = Episodes(obs=[r.obs for r in recs], dim_names=monitor_names("velocity"), dt=0.02)
    return StalenessGuard().fit(eps).to_dict()


def test_frozen_imu_is_substituted_and_the_walk_survives(walker, staleness):
    """With the IMU frozen the plain walk falls within a second; substituting the IMU channels by a
    (perfect) prediction keeps the robot up, and the policy and the monitor both see the
    prediction instead of the frozen reading."""
    plain = walker.run(7702, 6.0, fault="frozen_sensor", onset=100)
    assert plain.meta["fault_params"]["target"] == "imu" and 0 <= plain.fall_step < 200
    oracle = _Oracle(walker, staleness)
    guard = MonitorInTheLoop(oracle, walker, response="substitute")
    rec = walker.run(7702, 6.0, fault="frozen_sensor", onset=100, on_step=guard)
    assert rec.fall_step < 0
    assert 100 <= guard.first_substitution <= 106
    imu = [guard.sub.dim_names.index(n) for n in ("base_ang_vel_x", "proj_grav_z")]
    assert guard.sub.ever[imu].all() and not guard.sub.ever[9:].any()  # joints left alone
    seen = np.array(oracle.seen)
    frozen = rec.obs[guard.first_substitution :, imu]
    assert np.ptp(frozen, axis=0).max() == 0.0  # the sensor really is stuck
    live = np.ptp(seen[guard.first_substitution :, imu], axis=0)
    assert live[0] > 0.1 and live[1] > 0.0  # gyro and gravity move again for policy and monitor
    assert guard.escalation_step is None and guard.steps_substituted.sum() > 190


IMU = ("base_ang_vel_x", "base_ang_vel_y", "base_ang_vel_z", "proj_grav_x", "proj_grav_y",
       "proj_grav_z")


class _ImuNamer(_Oracle):
    """The oracle, except that from 3 steps after the fault's onset every verdict is an alarm
    naming the IMU (what the monitor does on these walks, docs/monitor.md)."""

    def __init__(self, sim, onset):
        super().__init__(sim, None)
        self.onset = onset

    def step(self, obs, action):
        super().step(obs, action)
        named = len(self.seen) >= self.onset + 3
        return SimpleNamespace(is_anomaly=named, triggered=IMU if named else ())


@pytest.mark.parametrize(("fault", "seed"), [("imu_frame", 4), ("imu_frame", 7), ("imu_frame", 14),
                                             ("frozen_sensor", 7), ("frozen_sensor", 11)])  # fmt: skip
def test_a_rotated_or_frozen_imu_is_replaced_by_the_kinematic_estimate_and_the_walk_stays_up(
        walker, fault, seed):  # fmt: skip
    """Substitution by source: walks that fall with the IMU rotated by 18-25 deg, or frozen, stay
    up when the named IMU comes from the kinematic orientation estimate; the joints keep their
    readings. No staleness statistics here: a frozen IMU must not be released because its stuck
    reading happens to agree with the estimate. (Of the walks of seeds 0-39 that fall, 14 of 16
    rotated and 10 of 11 frozen stay up with the IMU named 3 steps after the onset.)"""
    plain = walker.run(seed, 6.0, fault=fault, onset=100)
    assert plain.meta["fault_params"].get("target", "imu") == "imu" and 0 <= plain.fall_step
    guard = MonitorInTheLoop(_ImuNamer(walker, 100), walker, response="substitute", estimate=True)
    rec = walker.run(seed, 6.0, fault=fault, onset=100, on_step=guard)
    assert rec.fall_step < 0 and guard.escalation_step is None
    imu = [guard.sub.dim_names.index(n) for n in IMU]
    assert guard.sub.ever[imu].all() and guard.sub.from_estimate[imu].all()
    assert not guard.sub.ever[9:].any()


class _MaskedOracle(_Oracle):
    """The oracle as a monitor trained with channel masking: it records what it is told is
    missing."""

    channel_mask = True

    def reset(self):
        super().reset()
        self.missing: list[np.ndarray | None] = []

    def step(self, obs, action, missing=None):
        self.missing.append(None if missing is None else np.array(missing))
        return super().step(obs, action)


@pytest.mark.parametrize("reconstruct", [True, False])
def test_a_channel_mask_monitor_is_told_which_channels_are_its_own_prediction(walker, staleness,
                                                                              reconstruct):  # fmt: skip
    """Cross-channel reconstruction: on every substituted step the monitor is told exactly the
    channels substituted from its prediction; with ``reconstruct=False`` it is told nothing."""
    from rapt.monitor.substitute import SubstitutionConfig

    oracle = _MaskedOracle(walker, staleness)
    guard = MonitorInTheLoop(oracle, walker, response="substitute",
                             substitution=SubstitutionConfig(reconstruct=reconstruct))  # fmt: skip
    walker.run(7702, 3.0, fault="frozen_sensor", onset=100, on_step=guard)
    subst = guard.steps_substituted
    told = [m for m in oracle.missing if m is not None]
    if not reconstruct:
        assert subst.sum() > 40 and not told
        return
    assert len(told) == subst.sum() > 40
    imu = [guard.sub.dim_names.index(n) for n in ("base_ang_vel_x", "proj_grav_z")]
    assert all(m[imu].all() and not m[9:].any() for m in told)  # the IMU, nothing else
    assert all(oracle.missing[t] is None for t in np.flatnonzero(~subst))


def test_stand_and_stop_need_no_prediction(walker):
    """The responses that do not substitute work with any monitor (no predict_next needed)."""

    class _AlarmAt:
        def reset(self):
            self.t = 0

        def step(self, obs, action):
            self.t += 1
            return SimpleNamespace(is_anomaly=self.t > 10)

    guard = MonitorInTheLoop(_AlarmAt(), walker, response="stop")
    assert len(walker.run(3, 1.0, on_step=guard).obs) == 10


@pytest.mark.parametrize(("fault", "cause"), [("obs_swap", "sensor"), ("imu_frame", "sensor")])
def test_physical_checks_at_detection_name_a_sensor_cause(walker, fault, cause):
    """From the raw log up to 0.5 s after an alarm 0.1 s after the onset, the physical checks
    point to a sensor fault for swapped joint readings and a rotated IMU (the table substitutes)."""
    from rapt.integrations.accommodation import cause_at_detection
    from rapt.monitor.substitute import ResponsePolicy
    from rapt.sim.sensors import action_names, channel_schema

    rec = walker.run(21, 6.0, fault=fault, onset=200, severity=1.0)
    got, why = cause_at_detection(rec.obs[:230], rec.actions[:230],
                                  channel_schema("velocity", walker.g1), action_names(), 0.02,
                                  205, ResponsePolicy())  # fmt: skip
    assert got == cause, why
    assert ResponsePolicy().response(got) == "substitute"


def test_physical_checks_do_not_blame_a_sensor_on_a_nominal_walk(walker):
    """On a nominal log the same checks find no sensor evidence."""
    from rapt.integrations.accommodation import cause_at_detection
    from rapt.monitor.substitute import ResponsePolicy
    from rapt.sim.sensors import action_names, channel_schema

    rec = walker.run(22, 6.0)
    got, why = cause_at_detection(rec.obs[:230], rec.actions[:230],
                                  channel_schema("velocity", walker.g1), action_names(), 0.02,
                                  205, ResponsePolicy())  # fmt: skip
    assert got != "sensor", why
