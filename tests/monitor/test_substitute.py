"""Channel substitution: frozen channels replaced by the prediction, envelope, bound, backends."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.channels import ChannelSchema
from rapt.errors import ConfigError
from rapt.monitor import Monitor
from rapt.monitor.monitor import BatchMonitor
from rapt.monitor.scorer import Scorer
from rapt.monitor.substitute import (
    ChannelSubstitution,
    ResponsePolicy,
    SubstitutionConfig,
    envelope,
)


@pytest.fixture(scope="module")
def ckpt():
    """A small forward-dynamics monitor of the synthetic oscillators (trained in ~10 s)."""
    from rapt.data import split_episodes
    from rapt.data.synthetic import generate_oscillators
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    nominal = generate_oscillators(40, 10.0, seed=11)
    split = split_episodes(nominal, (0.6, 0.1, 0.3), seed=0)
    cfg = preset("tiny", nominal.obs_dim, nominal.action_dim, objective="forward_dynamics")
    ck = train_model(split.train, split.val, cfg,
                     TrainConfig(max_updates=300, eval_every=100, batch_size=16, seed=0),
                     progress=False)  # fmt: skip
    return calibrate_checkpoint(ck, split.calib)[0]


@pytest.fixture(scope="module")
def schema(ckpt):
    """x_k / v_k: position and velocity of joint k; u_k: the last command (not a sensor)."""
    roles = {n: {"role": "joint_pos" if n[0] == "x" else "joint_vel", "joint": f"j{n[1:]}"}
             for n in ckpt.dim_names if n[0] in "xv"}  # fmt: skip
    return ChannelSchema.from_role_map(ckpt.dim_names, roles, source="test")


@pytest.fixture(scope="module")
def episode():
    from rapt.data.synthetic import generate_oscillators

    ep = generate_oscillators(1, 10.0, seed=12)
    return ep.obs[0], ep.actions[0]


def _monitor(ckpt, backend: str) -> Monitor:
    return Monitor(BatchMonitor(Scorer(ckpt), _calibration(ckpt)), backend=backend)


def _calibration(ckpt):
    from rapt.calibrate.gates import Calibration

    return Calibration.from_dict(ckpt.calibration)


def _stream(mon, sub, obs, act, freeze=None, at=200):
    """Stream an episode with channel ``freeze`` stuck from step ``at``; substituted stream out."""
    mon.reset()
    sub.reset()
    rows, active = [], []
    for t in range(len(obs)):
        raw = obs[t].copy()
        if freeze is not None and t >= at:
            raw[freeze] = obs[at, freeze]
        o = sub.begin(raw, mon.predict_next(), mon.prediction_std()).copy()
        sub.observe(mon.step(o, act[t]))
        rows.append(o)
        active.append(sub.active.copy())
    return np.array(rows), np.array(active)


def test_frozen_channel_is_replaced_by_a_prediction_that_tracks_the_truth(ckpt, schema, episode):
    """A channel stuck at one value is flagged within a few steps and substituted; the substituted
    values follow the real signal far better than the stuck reading does."""
    obs, act = episode
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, schema, SubstitutionConfig(max_s=30.0, release_s=1.0))
    j = ckpt.dim_names.index("x1")
    out, active = _stream(mon, sub, obs, act, freeze=j, at=200)
    first = int(np.flatnonzero(active[:, j])[0])
    assert 200 < first < 215
    assert active[first:, j].all()
    assert active[first, ckpt.dim_names.index("v1")]  # its sibling, released once it agrees
    assert not active[:, ckpt.dim_names.index("x2")].any()
    stuck = np.abs(obs[200, j] - obs[first:, j]).mean()
    err = np.abs(out[first:, j] - obs[first:, j]).mean()
    assert err < 0.3 * stuck, (err, stuck)


def test_substituted_values_stay_inside_the_envelope(ckpt, schema, episode):
    """Predictions are clamped into the declared envelope, and into the calibration's range
    bounds where a channel declares none."""
    obs, act = episode
    j = ckpt.dim_names.index("x1")
    tight = schema.with_envelope({"x1": (-0.05, 0.05)})
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, tight, SubstitutionConfig(max_s=30.0))
    cal = mon.calibration
    lo, hi = envelope(tight, cal.range_lo, cal.range_hi)
    assert (lo[j], hi[j]) == (np.float32(-0.05), np.float32(0.05))
    v = ckpt.dim_names.index("v1")
    assert (lo[v], hi[v]) == (np.float32(cal.range_lo[v]), np.float32(cal.range_hi[v]))
    out, active = _stream(mon, sub, obs, act, freeze=j, at=200)
    assert active[:, j].sum() > 250
    sel = active[:, j]
    assert (out[sel, j] >= -0.05).all() and (out[sel, j] <= 0.05).all()
    assert (np.abs(out[sel, j]) > 0.049).any()  # the clamp was needed: the signal swings wider


def test_substitution_escalates_after_its_bound(ckpt, schema, episode):
    """A channel that never recovers stays substituted until ``max_s``, then escalates."""
    obs, act = episode
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, schema, SubstitutionConfig(max_s=2.0, release_s=0.5))
    j = ckpt.dim_names.index("x1")
    mon.reset()
    sub.reset()
    esc = None
    for t in range(len(obs)):
        raw = obs[t].copy()
        if t >= 200:
            raw[j] = obs[200, j]
        o = sub.begin(raw, mon.predict_next(), mon.prediction_std())
        if t == 201 + 10:
            start = t
            assert sub.active[j] and sub.escalated is None
        sub.observe(mon.step(o, act[t]))
        if sub.escalated and esc is None:
            esc = t
    assert esc is not None and "2 s" in sub.escalated
    assert 100 <= esc - 200 <= 100 + 15 and esc > start


def test_a_recovered_channel_is_released(ckpt, schema, episode):
    """A channel frozen for 1 s, then live again, is released after ``release_s`` of agreement."""
    obs, act = episode
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, schema, SubstitutionConfig(release_s=0.5))
    j = ckpt.dim_names.index("x1")
    mon.reset()
    sub.reset()
    active = []
    for t in range(len(obs)):
        raw = obs[t].copy()
        if 200 <= t < 250:
            raw[j] = obs[200, j]
        sub.observe(mon.step(sub.begin(raw, mon.predict_next(), mon.prediction_std()), act[t]))
        active.append(sub.active[j])
    active = np.array(active)
    assert active[220] and not active[250 + 25 + 40 :].any() and sub.escalated is None


def test_substituted_stream_is_the_same_in_numpy_and_fused_backends(ckpt, schema, episode):
    """The substituted stream, which feeds back into the model, agrees between the backends."""
    pytest.importorskip("numba")
    obs, act = episode
    j = ckpt.dim_names.index("v2")
    cfg = SubstitutionConfig(max_s=30.0)
    runs = {}
    for backend in ("numpy", "fused"):
        mon = _monitor(ckpt, backend)
        assert mon.backend == backend
        runs[backend] = _stream(mon, ChannelSubstitution.from_monitor(mon, schema, cfg), obs, act,
                                freeze=j, at=150)  # fmt: skip
    (on, an), (of, af) = runs["numpy"], runs["fused"]
    assert an[:, j].sum() > 250
    np.testing.assert_array_equal(an, af)
    np.testing.assert_allclose(on, of, atol=1e-4)


def test_too_many_flagged_channels_escalate_without_substituting(ckpt, schema, episode):
    """When most sensors are flagged there is nothing left to predict them from: escalate."""
    obs, act = episode
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, schema, SubstitutionConfig(max_fraction=0.5))
    mon.reset()
    sub.reset()
    for t in range(5):
        mon.step(obs[t], act[t])
    sub.flag(["x0", "x1", "x2"])  # with their velocities: 6 of 8 sensor channels
    out = sub.begin(obs[5], mon.predict_next(), mon.prediction_std())
    assert not sub.active.any() and "channels flagged" in sub.escalated
    np.testing.assert_array_equal(out, obs[5])


def test_commands_are_never_substituted(ckpt, schema):
    """Only sensor roles are substitutable: naming a command channel does nothing."""
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, schema)
    sub.flag(["u0"])
    d = len(ckpt.dim_names)
    sub.begin(np.zeros(d), np.ones(d, np.float32), np.ones(d, np.float32))
    assert not sub.active.any()


def test_response_policy_maps_cause_to_response():
    """Sensor evidence substitutes, actuator and contact evidence stand, unknown the default."""
    pol = ResponsePolicy(default="stop")
    assert pol.cause(None, frozen=True)[0] == "sensor"
    imu = {"imu": {"jump": 9.0, "isolation": 5.0}}
    assert pol.response(pol.cause(imu)[0]) == "substitute"
    tr = {"tracking": {"joints": [{"name": "left_knee", "ratio": 6.0}]}}
    assert pol.cause(tr)[0] == "actuator" and pol.response("actuator") == "stand"
    shove = {"imu": {"gyro_peak": 5.0}}
    assert pol.cause(shove)[0] == "contact"
    assert pol.cause({"replayed": {"steps": 40, "lag": 3}})[0] == "latency"
    assert pol.cause({})[0] == "unknown" and pol.response("unknown") == "stop"
    with pytest.raises(ConfigError, match="cause 'motor'"):
        ResponsePolicy(table={"motor": "stand"})
    with pytest.raises(ConfigError, match="response 'run'"):
        ResponsePolicy(table={"sensor": "run"})


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="roles"):
        SubstitutionConfig(roles=("command",))
    with pytest.raises(ConfigError, match="release_s"):
        SubstitutionConfig(release_s=5.0, max_s=2.0)


def test_a_faulty_sensor_that_may_not_be_substituted_escalates(ckpt, schema):
    """With only positions substitutable, a flagged velocity escalates at once (substituting the
    others would leave the fault in the loop); a flagged position is substituted."""
    mon = _monitor(ckpt, "numpy")
    sub = ChannelSubstitution.from_monitor(mon, schema, SubstitutionConfig(roles=("joint_pos",)))
    d = len(ckpt.dim_names)
    sub.flag(["x1"])
    sub.begin(np.zeros(d), np.ones(d, np.float32), np.ones(d, np.float32))
    assert sub.substituted == ("x1",) and sub.escalated is None
    sub.flag(["v2"])
    assert "v2" in sub.escalated
    sub.reset()
    assert sub.escalated is None and not sub.active.any()
