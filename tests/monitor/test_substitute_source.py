"""Substitution by source: the IMU channels from an attached estimate, the joints from the prediction."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.channels import ChannelSchema, ChannelSpec
from rapt.errors import ConfigError
from rapt.monitor.substitute import ChannelSubstitution, SubstitutionConfig

JOINTS = "abcde"  # enough sensor channels that the IMU and one joint are under max_fraction
D = 6 + 2 * len(JOINTS) + 1


def _schema() -> ChannelSchema:
    specs = [ChannelSpec(f"gyro_{a}", "gyro", axis=a, group="imu") for a in "xyz"]
    specs += [ChannelSpec(f"grav_{a}", "gravity", axis=a, group="imu", lo=-1.0, hi=1.0)
              for a in "xyz"]  # fmt: skip
    for j in JOINTS:
        specs += [ChannelSpec(f"q_{j}", "joint_pos", joint=j), ChannelSpec(f"dq_{j}", "joint_vel", joint=j)]
    specs.append(ChannelSpec("act_a", "last_action", joint="a"))
    return ChannelSchema(tuple(specs), source="test")


class _Estimate:
    """Reports a fixed gyro and gravity; records what it was given."""

    def __init__(self, gyro=(0.5, 0.5, 0.5), gravity=(0.0, 0.6, -0.8)):
        self.gyro, self.gravity = np.array(gyro), np.array(gravity)
        self.calls: list[tuple[np.ndarray, bool]] = []

    def provides(self):
        return np.arange(6), np.full(6, 0.01)

    def reset(self):
        self.calls.clear()

    def update(self, obs, trusted, out):
        self.calls.append((np.array(obs), trusted))
        out[0:3], out[3:6] = self.gyro, self.gravity


def _sub(estimate=None, **cfg):
    cfg = {"use_staleness": False} | cfg
    s = ChannelSubstitution(_schema(), np.full(D, -5.0), np.full(D, 5.0), 0.02,
                            SubstitutionConfig(**cfg), estimate=estimate)  # fmt: skip
    s.reset()
    return s


RAW = np.r_[0.1, 0.1, 0.1, 0.0, 0.0, -1.0, np.linspace(0.3, 0.7, D - 6)].astype(np.float32)
MEAN = np.full(D, 0.2, np.float32)
STD = np.full(D, 0.1, np.float32)


def test_named_imu_comes_from_the_estimate_and_joints_from_the_prediction():
    est = _Estimate()
    sub = _sub(est)
    np.testing.assert_array_equal(sub.begin(RAW, MEAN, STD), RAW)  # nothing flagged yet
    assert est.calls[-1][1] is True  # the estimate reads the IMU while it is believed
    sub.flag(["grav_x", "q_a"])
    out = sub.begin(RAW, MEAN, STD).copy()
    np.testing.assert_allclose(out[0:3], est.gyro)  # the whole IMU (siblings) from the estimate
    np.testing.assert_allclose(out[3:6], est.gravity)
    np.testing.assert_allclose(out[6:8], 0.2)  # joint a (position and velocity): the prediction
    np.testing.assert_allclose(out[8:], RAW[8:])  # the other joints and the action untouched
    obs_seen, trusted = est.calls[-1]
    assert trusted is False  # the IMU is substituted: the estimate may not read it
    np.testing.assert_allclose(obs_seen[6:8], 0.2)  # ... and sees joint a as substituted
    assert sub.from_estimate[:6].all() and not sub.from_estimate[6:].any()


def test_without_an_estimate_every_channel_comes_from_the_prediction():
    sub = _sub()
    sub.begin(RAW, MEAN, STD)
    sub.flag(["grav_x"])
    out = sub.begin(RAW, MEAN, STD)
    np.testing.assert_allclose(out[0:6], 0.2)


def test_estimate_roles_pick_the_source_per_role():
    """estimate_roles=("gravity",): the gravity from the estimate, the gyro from the prediction."""
    est = _Estimate()
    sub = _sub(est, estimate_roles=("gravity",))
    sub.begin(RAW, MEAN, STD)
    sub.flag(["gyro_x"])
    out = sub.begin(RAW, MEAN, STD)
    np.testing.assert_allclose(out[0:3], 0.2)
    np.testing.assert_allclose(out[3:6], est.gravity)
    with pytest.raises(ConfigError, match="estimate_roles|roles"):
        SubstitutionConfig(estimate_roles=("command",))


def test_estimated_channels_release_in_a_fixed_band_around_the_estimate():
    """A live reading that agrees with the estimate is released after release_s; one 5 sigma off
    the estimate stays substituted (the prediction's band would have widened to take it), and so
    does a stuck one that agrees (no live IMU repeats a reading exactly)."""
    est = _Estimate(gyro=(0.1, 0.1, 0.1), gravity=(0.0, 0.0, -1.0))
    sub = _sub(est, release_s=0.2, max_s=5.0)
    sub.begin(RAW, MEAN, STD)
    sub.flag(["grav_z"])
    for _ in range(15):
        sub.begin(RAW, MEAN, STD)
    assert sub.active[3]  # agrees with the estimate, but stuck: held
    live = lambda k: RAW + np.where(np.arange(len(RAW)) < 6, 1e-4 * (k % 2), 0.0).astype(np.float32)  # noqa: E731
    sub.reset()
    sub.begin(live(0), MEAN, STD)
    sub.flag(["grav_z"])
    for k in range(15):
        sub.begin(live(k + 1), MEAN, STD)
    assert not sub.active.any()  # RAW's IMU equals the estimate: released within 0.3 s
    off = RAW.copy()
    off[3] += 0.05  # 5 x the estimate's 0.01, inside 3 x 0.1 x sqrt(1 + k) of the prediction
    sub.reset()
    sub.begin(off, MEAN, STD)
    sub.flag(["grav_z"])
    for _ in range(100):
        sub.begin(off, MEAN, STD)
    assert sub.active[3]


def test_joints_the_model_names_with_the_imu_are_left_alone_while_the_estimate_replaces_it():
    """An alarm naming the gravity and a joint: with the estimate the IMU is substituted and the
    joint is not (the policy's reaction to a wrong IMU shows on the joints); with
    others_with_estimate, or without an estimate, the joint is substituted too."""
    from types import SimpleNamespace

    verdict = SimpleNamespace(is_anomaly=True, triggered=("grav_x", "q_b"))
    got = {}
    for name, est, cfg in (("estimate", _Estimate(), {}),
                           ("estimate, others too", _Estimate(), {"others_with_estimate": True}),
                           ("prediction", None, {})):  # fmt: skip
        sub = _sub(est, **cfg)
        sub.begin(RAW, MEAN, STD)
        sub.observe(verdict)
        sub.begin(RAW, MEAN, STD)
        got[name] = sub.substituted
    assert got["estimate"] == ("gyro_x", "gyro_y", "gyro_z", "grav_x", "grav_y", "grav_z")
    assert set(got["estimate, others too"]) == set(got["estimate"]) | {"q_b", "dq_b"}
    assert got["prediction"] == got["estimate, others too"]
