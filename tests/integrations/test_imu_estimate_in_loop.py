"""In the loop of the G1: a frozen or rotated IMU replaced by the kinematic orientation estimate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def walker():
    from rapt.sim.assets import assets_available

    if not assets_available():
        pytest.skip("G1 assets not installed (rapt sim install-assets)")
    from rapt.sim import Simulator

    return Simulator("velocity", "ppo")


@pytest.fixture(scope="module")
def staleness(walker):
    from rapt.data import Episodes
    from rapt.monitor.staleness import StalenessGuard
    from rapt.sim.sensors import monitor_names

    recs = [walker.run(s, 6.0) for s in (11, 12)]
    eps = Episodes(obs=[r.obs for r in recs], dim_names=monitor_names("velocity"), dt=0.02)
    return StalenessGuard().fit(eps).to_dict()


class _UprightModel:
    """A stand-in forward-dynamics monitor with the failure the benchmark's model showed: it
    predicts the last reading, with an upright and still IMU. It alarms from step ``alarm_at`` on,
    naming ``names`` (the monitor naming the IMU); frozen channels are found by the staleness
    statistics as in a calibrated monitor."""

    def __init__(self, staleness, alarm_at=None, names=()):
        from rapt.sim.sensors import monitor_names

        self.dim_names = monitor_names("velocity")
        d = len(self.dim_names)
        self.calibration = SimpleNamespace(range_lo=np.full(d, -50.0), range_hi=np.full(d, 50.0),
                                           staleness=staleness)  # fmt: skip
        self.alarm_at, self.names = alarm_at, tuple(names)
        self.seen: list[np.ndarray] = []

    def reset(self):
        self.last, self.t, self.seen = None, 0, []

    def predict_next(self, out=None):
        if self.last is None:
            return None
        p = self.last.copy()
        p[0:3], p[3:6] = 0.0, (0.0, 0.0, -1.0)
        return p

    def prediction_std(self, out=None):
        return np.full(len(self.dim_names), 0.05, np.float32)

    def step(self, obs, action):
        self.last = np.array(obs, np.float32)
        self.seen.append(self.last)
        self.t += 1
        alarm = self.alarm_at is not None and self.t > self.alarm_at
        return SimpleNamespace(is_anomaly=alarm, triggered=self.names if alarm else ())


def _run(walker, model, fault, estimate, **kw):
    from rapt.sim.safety import MonitorInTheLoop

    guard = MonitorInTheLoop(model, walker, response="substitute", estimate=estimate)
    return walker.run(**kw, fault=fault, on_step=guard), guard


def test_a_frozen_imu_is_replaced_by_the_estimate_and_the_walk_stays_up(walker, staleness):
    """Seed 7702, the IMU frozen at step 100 of a 6-s walk: without a monitor it falls within a
    second; substituted by a model that predicts an upright robot it falls too; substituted by the
    kinematic estimate (the joints left to the prediction) it walks on, the policy and the monitor
    seeing a gravity direction that moves with the true one."""
    from rapt.monitor.orientation import gravity_error_deg
    from rapt.sim._math import projected_gravity

    kw = {"seed": 7702, "seconds": 6.0, "onset": 100}
    plain = walker.run(**kw, fault="frozen_sensor")
    assert plain.meta["fault_params"]["target"] == "imu" and 0 <= plain.fall_step < 200
    pred, _ = _run(walker, _UprightModel(staleness), "frozen_sensor", False, **kw)
    assert pred.fall_step >= 0
    model = _UprightModel(staleness)
    rec, guard = _run(walker, model, "frozen_sensor", True, **kw)
    assert rec.fall_step < 0
    assert 100 <= guard.first_substitution <= 106 and guard.escalation_step is None
    imu = guard.sub.dim_names.index("proj_grav_x")
    assert guard.sub.ever[:6].all() and not guard.sub.ever[6:].any()  # the IMU, and only it
    seen = np.array(model.seen)[guard.first_substitution :]
    true_g = np.array([projected_gravity(q) for q in
                       rec.base_state[guard.first_substitution :, 3:7].astype(np.float64)])  # fmt: skip
    assert np.ptp(rec.obs[guard.first_substitution :, imu]) == 0.0  # the reading is stuck
    err = gravity_error_deg(seen[:, 3:6], true_g)
    assert np.median(err) < 2.0 and np.percentile(err, 99) < 8.0


def test_a_rotated_imu_named_by_the_monitor_is_replaced_and_the_walk_stays_up(walker, staleness):
    """Seed 36, the IMU rotated 25 deg at step 100: without a monitor the walk falls; with the IMU
    named 3 steps after the onset and substituted from the prediction it falls; from the estimate
    (the kinematic tilt, the gyro through its bias state) it stays up."""
    kw = {"seed": 36, "seconds": 6.0, "onset": 100, "severity": 1.0}
    plain = walker.run(**kw, fault="imu_frame")
    assert plain.fall_step >= 0 and plain.meta["fault_params"]["angle_deg"] == pytest.approx(25.0)
    named = {"alarm_at": 103, "names": ("proj_grav_x",)}
    pred, _ = _run(walker, _UprightModel(staleness, **named), "imu_frame", False, **kw)
    assert pred.fall_step >= 0
    rec, guard = _run(walker, _UprightModel(staleness, **named), "imu_frame", True, **kw)
    assert rec.fall_step < 0
    assert guard.first_substitution == 104 and guard.sub.ever[:6].all()
