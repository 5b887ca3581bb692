"""Observation latency: a replayed reading gives the lag and its onset exactly, and the late
reading is brought back to the present (first order, and through a forward model)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rapt.channels import ChannelSchema, ChannelSpec
from rapt.errors import ConfigError
from rapt.monitor.latency import LatencyCompensator, LatencyConfig, ModelPredictor

DT = 0.02
JOINTS = ["hip", "knee", "ankle", "elbow"]


def _schema() -> ChannelSchema:
    ch = [ChannelSpec(f"gyro_{a}", "gyro", axis=a) for a in "xyz"]
    ch += [ChannelSpec(f"grav_{a}", "gravity", axis=a) for a in "xyz"]
    ch += [ChannelSpec(f"q_{j}", "joint_pos", joint=j) for j in JOINTS]
    ch += [ChannelSpec(f"dq_{j}", "joint_vel", joint=j) for j in JOINTS]
    ch += [ChannelSpec("cmd_vx", "command", axis="vx")]
    return ChannelSchema(tuple(ch))


def _true_stream(n: int, rng) -> np.ndarray:
    """(n, 15) a robot rocking about x at a constant rate while its joints swing (exact
    kinematics: gravity turns with the gyro, positions integrate velocities), plus sensor
    noise."""
    t = np.arange(n) * DT
    w = 0.8
    out = np.zeros((n, 15))
    out[:, 0] = w
    out[:, 3:6] = np.stack([np.zeros(n), -np.sin(w * t), -np.cos(w * t)], axis=1)  # dg/dt = -w x g
    freq = np.array([1.0, 1.3, 0.7, 0.5])
    out[:, 6:10] = 0.3 * np.sin(2 * np.pi * freq * t[:, None])
    out[:, 10:14] = 0.3 * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t[:, None])
    out[:, 14] = 0.5
    return out + 1e-4 * rng.normal(size=out.shape) * (np.arange(15) < 14)


def _late(x: np.ndarray, onset: int, lag: int) -> np.ndarray:
    """The stream as received when every sensor reading is ``lag`` steps late from ``onset``
    (the command is never late)."""
    y = x.copy()
    y[onset:, :14] = x[onset - lag : len(x) - lag, :14]
    return y


@pytest.mark.parametrize("lag", [1, 2, 5, 8])
def test_a_replayed_reading_gives_the_lag_and_its_onset(lag):
    x = _true_stream(300, np.random.default_rng(lag))
    comp = LatencyCompensator(_schema(), DT)
    for row in _late(x, 120, lag):
        comp.update(row)
    assert comp.lag == lag and comp.onset_step == 120 and not comp.too_late


def test_a_nominal_stream_and_a_frozen_one_are_not_latency():
    rng = np.random.default_rng(0)
    x = _true_stream(300, rng)
    comp = LatencyCompensator(_schema(), DT)
    for row in x:
        comp.update(row)
    assert comp.lag == 0
    frozen = x.copy()
    frozen[100:160, :14] = x[100, :14]  # every sensor stuck for 1.2 s, then live again
    comp.reset()
    for row in frozen:
        comp.update(row)
    assert comp.lag == 0


def test_two_stalls_add_up():
    x = _true_stream(400, np.random.default_rng(1))
    y = _late(x, 100, 3)
    z = y.copy()
    z[250:] = y[250 - 4 : len(y) - 4]  # a second stall of 4 steps on the late stream
    comp = LatencyCompensator(_schema(), DT)
    for row in z:
        comp.update(row)
    assert comp.lag == 7 and comp.onset_step == 100


def test_the_first_order_prediction_brings_a_late_reading_back_to_the_present():
    x = _true_stream(300, np.random.default_rng(2))
    y = _late(x, 100, 6)
    comp = LatencyCompensator(_schema(), DT)
    late, comp_err = [], []
    for t, row in enumerate(y):
        out = comp.update(row)
        if t >= 110:
            late.append(np.abs(row - x[t])[[3, 4, 5, 6, 7, 8, 9]])
            comp_err.append(np.abs(out - x[t])[[3, 4, 5, 6, 7, 8, 9]])
    late, comp_err = np.median(late, axis=0), np.median(comp_err, axis=0)
    # gravity turns exactly with the gyro; positions to first order in their velocity
    assert (comp_err[:3] < 2e-3).all() and late[1:3].min() > 0.03
    assert (comp_err[3:] < 0.6 * late[3:]).all()
    assert np.allclose(comp.forward(y[200], 6)[3:6], x[200, 3:6], atol=2e-3)


class _LinearScorer:
    """A forward model that is exact for x' = A x + B a (normalised by mean/std)."""

    dynamics = True

    def __init__(self, a: np.ndarray, b: np.ndarray, mean, std):
        self.A, self.B = a, b
        self.mean, self.std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        self.cfg = SimpleNamespace(embed_dim=1)

    def predict(self, obs, z, actions, h):
        nxt = obs @ self.A.T + actions @ self.B.T
        return ((nxt - self.mean) / self.std).astype(np.float32), np.zeros_like(nxt), h


def test_the_model_predictor_rewinds_to_the_replayed_time_and_rolls_the_actions_forward():
    """With an exact model of x' = A x + B a, the present is recovered exactly from readings
    five steps late: the bookkeeping aligns every late reading with the action of its time."""
    rng = np.random.default_rng(3)
    d, n, lag, onset = 15, 200, 5, 80
    sensors = np.zeros(d, bool)
    sensors[:14] = True
    a_mat = np.eye(d) * 0.95
    a_mat[:14, :14] += 0.01 * rng.normal(size=(14, 14))
    a_mat[14, :] = 0.0
    a_mat[14, 14] = 1.0  # the command holds (it is never late)
    b_mat = np.zeros((d, 2))
    b_mat[:14] = 0.1 * rng.normal(size=(14, 2))
    scorer = _LinearScorer(a_mat, b_mat, np.zeros(d), np.ones(d))
    comp = LatencyCompensator(_schema(), DT, predictor=ModelPredictor(scorer))
    x = np.zeros(d)
    x[:14] = rng.normal(size=14)
    x[14] = 0.5
    truth, actions = [x.copy()], []
    for _ in range(n):
        actions.append(rng.normal(size=2))
        truth.append(a_mat @ truth[-1] + b_mat @ actions[-1])
    truth = np.array(truth[:n])
    received = _late(truth, onset, lag)
    errors = []
    for t in range(n):
        out = comp.update(received[t])
        comp.record_action(actions[t])
        if t >= onset:
            errors.append(np.abs(out[:14] - truth[t, :14]).max())
    assert comp.lag == lag
    assert max(errors) < 1e-4
    assert np.abs(received[onset + 20, :14] - truth[onset + 20, :14]).max() > 0.05  # late indeed


def test_bad_settings_name_the_fix():
    with pytest.raises(ConfigError, match="max_lag"):
        LatencyConfig(max_lag=0)
    with pytest.raises(ConfigError, match="match_fraction"):
        LatencyConfig(match_fraction=0.2)
    with pytest.raises(ConfigError, match="forward_dynamics"):
        ModelPredictor(SimpleNamespace(dynamics=False))
    few = ChannelSchema((ChannelSpec("gyro_x", "gyro", axis="x"), ChannelSpec("c", "command")))
    with pytest.raises(ConfigError, match="at least 4 sensor channels"):
        LatencyCompensator(few, DT)


@pytest.mark.parametrize("backend", ["numpy", "fused"])
def test_the_streaming_monitor_flags_a_replayed_input_with_its_lag(dynamics_ckpt, test_set,
                                                                   tmp_path, backend):  # fmt: skip
    """check_latency: the step on which the readings jump back is a data-quality anomaly that
    names the lag, on both backends; the live stream before it is never flagged for latency."""
    from rapt.monitor import Monitor

    if backend == "fused":
        pytest.importorskip("numba")
    names = dynamics_ckpt.dim_names
    roles = {n: {"role": "joint_pos" if n.startswith("x") else "joint_vel", "joint": f"j{n[1:]}"}
             for n in names if n[0] in "xv"}  # fmt: skip
    schema = ChannelSchema.from_role_map(names, roles, source="test")
    path = dynamics_ckpt.with_channels(schema).save(tmp_path / "ckpt")
    mon = Monitor.from_checkpoint(path, check_latency=True, backend=backend)
    assert mon.backend == backend
    obs, act = test_set.obs[0], test_set.actions[0]
    late = obs.copy()
    late[60:, :8] = obs[57:-3, :8]  # every sensor reading 3 steps late from step 60
    flagged = {}
    mon.reset()
    for t in range(len(late)):
        v = mon.step(late[t], act[t])
        if v.data_quality and "late" in v.data_quality:
            flagged[t] = (v.data_quality, v.is_anomaly)
    assert list(flagged) == [60] and mon.latency_lag == 3
    reason, alarm = flagged[60]
    assert alarm and "3 step(s) late" in reason
    with pytest.raises(ConfigError, match="channel roles"):
        Monitor.from_checkpoint(dynamics_ckpt.save(tmp_path / "plain"), check_latency=True)
