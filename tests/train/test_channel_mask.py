"""Training with channel masking: which channels are hidden together, and what it buys."""

from __future__ import annotations

import numpy as np

from rapt.data import Episodes
from rapt.model import preset
from rapt.monitor.scorer import Scorer
from rapt.train.config import TrainConfig
from rapt.train.masking import ChannelMasker, mask_groups
from rapt.train.trainer import train_model


def test_groups_follow_what_a_deployment_substitutes_together():
    from rapt.sim.sensors import channel_schema

    schema = channel_schema("velocity")
    groups = [[schema.names[i] for i in g] for g in mask_groups(schema.names, schema)]
    assert ["base_ang_vel_x", "base_ang_vel_y", "base_ang_vel_z", "proj_grav_x", "proj_grav_y",
            "proj_grav_z"] in groups  # one IMU  # fmt: skip
    assert ["q_left_knee", "dq_left_knee"] in groups  # one joint's readings
    hidden = {n for g in groups for n in g}
    assert not any(n.startswith(("cmd_", "act_")) for n in hidden)  # commands, actions: never
    assert len(groups) == 1 + 29  # the IMU and every joint
    assert [g.tolist() for g in mask_groups(["a", "b"], None)] == [[0], [1]]  # no schema: each alone


def test_masks_hide_a_group_from_a_step_to_the_window_end():
    masker = ChannelMasker([np.array([0, 1]), np.array([2])], obs_dim=4, prob=1.0)
    ind = masker.sample(np.random.default_rng(0), batch=64, span=20)
    assert ind[..., 3].sum() == 0  # a channel in no group is never hidden
    for b in range(64):
        hidden = ind[b].any(axis=0)
        assert hidden.any()
        first = int(np.argmax(ind[b].any(axis=1)))
        assert ind[b, first:][:, hidden].all() and not ind[b, :first].any()  # on until the end
        assert hidden[0] == hidden[1]  # a group goes together


def _coupled(n: int, steps: int, seed: int) -> Episodes:
    """x0: a slow random walk; x3 = x0 + noise, a second, noisier sensor of the same quantity;
    s, c: a clock. A model reading x0 leans on x0's own past; without it, x3 still tells."""
    rng = np.random.default_rng(seed)
    obs, act = [], []
    for _ in range(n):
        x0 = np.zeros(steps)
        for t in range(1, steps):
            x0[t] = 0.995 * x0[t - 1] + 0.05 * rng.normal()
        tt = np.arange(steps) * 0.1 + rng.uniform(0, 6.28)
        x3 = x0 + 0.2 * rng.normal(size=steps)
        obs.append(np.stack([x0, np.sin(tt), np.cos(tt), x3], 1))
        act.append(rng.normal(0, 1, (steps, 1)))
    return Episodes(obs, ["x0", "s", "c", "x3"], act, dt=0.02)


def _dropped_error(ckpt, test: Episodes, mark_missing: bool, start: int = 100, steps: int = 180):
    """RMS error of the prediction of x0 from 30 steps after it is dropped to the end, with x0
    fed the prediction (open loop) and, with ``mark_missing``, marked missing."""
    sc = Scorer(ckpt)
    errs = []
    miss = np.array([[True, False, False, False]])
    for o, a in zip(test.obs, test.actions):
        st = sc.init_state(1)
        for t in range(start + steps):
            x = o[t : t + 1].copy()
            if t >= start:
                pred = st.pred_mu[0, 0] * sc.std[0] + sc.mean[0]
                if t >= start + 30:
                    errs.append(pred - o[t, 0])
                x[0, 0] = pred
            sc.step(x, a[t : t + 1], st, missing=miss if mark_missing and t >= start else None)
    return float(np.sqrt(np.mean(np.square(errs))))


def test_masked_training_rebuilds_a_dropped_channel_better_than_the_open_loop_prediction():
    train, val, test = _coupled(48, 200, 0), _coupled(8, 200, 1), _coupled(6, 300, 2)
    cfg = TrainConfig(max_updates=300, eval_every=100, threads=1, window=32, burn_in=16)
    err = {}
    for mask in (False, True):
        model = preset("tiny", 4, 1, objective="forward_dynamics", channel_mask=mask)
        ckpt = train_model(train, val, model, cfg, progress=False)
        err[mask] = _dropped_error(ckpt, test, mark_missing=mask)
    assert err[True] < 0.8 * err[False], err
