"""A model trained with channel masking: scored unchanged by every backend when nothing is
missing, and a missing channel is read as missing on both monitor backends."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from rapt.calibrate import Calibration, GateConfig, fit_calibration
from rapt.checkpoint import Checkpoint
from rapt.data.normalize import Normalizer
from rapt.data.synthetic import generate_oscillators
from rapt.model import preset
from rapt.monitor import BatchMonitor, Monitor, Scorer
from rapt.monitor.runtime import NumpyNet


@cache
def masked_checkpoint(channel_mask: bool = True) -> Checkpoint:
    """A random-weight tiny forward-dynamics monitor (torch's initialisation), calibrated."""
    import torch

    from rapt.model.network import RaptNet

    nominal = generate_oscillators(4, 6.0, seed=31)
    cfg = preset("tiny", nominal.obs_dim, nominal.action_dim, objective="forward_dynamics",
                 channel_mask=channel_mask)  # fmt: skip
    torch.manual_seed(0)
    net = RaptNet(cfg)
    if channel_mask:  # the indicator's columns must matter when a channel is missing
        with torch.no_grad():
            net.inp.weight[:, cfg.scored_input_dim:].normal_(0.0, 1.0)
    weights = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    ckpt = Checkpoint(cfg, weights, Normalizer.fit(nominal.obs), nominal.dim_names, nominal.dt,
                      Normalizer.fit(nominal.actions), nominal.action_names)  # fmt: skip
    calib = generate_oscillators(6, 20.0, seed=32)
    cal = fit_calibration(Scorer(ckpt).score_episodes(calib), ckpt.dim_names,
                          GateConfig(target_per_hour=200.0), dt=calib.dt)  # fmt: skip
    return ckpt.with_calibration(cal.to_dict())


def test_nothing_missing_is_the_plain_view_exactly():
    """The whole network with a zero indicator computes what its scoring view computes."""
    ckpt = masked_checkpoint()
    view = ckpt.scoring_view()
    assert not view.model.channel_mask and ckpt.model.channel_mask
    assert view.weights["inp.weight"].shape[1] == ckpt.model.input_dim - ckpt.model.obs_dim
    full, plain = NumpyNet(ckpt.model, ckpt.weights), NumpyNet(view.model, view.weights)
    rng = np.random.default_rng(0)
    h1 = h2 = np.zeros((3, ckpt.model.embed_dim), np.float32)
    for _ in range(20):
        x = rng.normal(size=(3, ckpt.model.scored_input_dim)).astype(np.float32)
        m1, v1, h1 = full.step(np.concatenate([x, np.zeros((3, ckpt.model.obs_dim), np.float32)], 1), h1)
        m2, v2, h2 = plain.step(x, h2)
        np.testing.assert_allclose(m1, m2, atol=1e-6)
        np.testing.assert_allclose(v1, v2, atol=1e-6)


def test_marking_a_channel_missing_reaches_the_network_and_not_its_score():
    """The same values, once marked missing: the next prediction changes (the indicator is read),
    the step's scores do not (a missing channel is scored as given)."""
    ckpt = masked_checkpoint()
    ep = generate_oscillators(1, 2.0, seed=33)[0]
    sc = Scorer(ckpt)
    preds, scores = [], []
    for mark in (False, True):
        st = sc.init_state(1)
        for t in range(30):
            miss = np.eye(1, ep.obs.shape[1], 0, dtype=bool) if mark and t >= 20 else None
            s = sc.step(ep.obs[t : t + 1], ep.actions[t : t + 1], st, missing=miss)
            if t == 20:  # scored against the prediction made before anything was missing
                scores.append(s.scores)
        preds.append(st.pred_mu.copy())
    assert np.abs(preds[0] - preds[1]).max() > 1e-3
    np.testing.assert_array_equal(scores[0], scores[1])


def test_missing_steps_agree_on_the_fused_and_numpy_monitors():
    """The kernel takes the mask indicator as an input: the same verdicts and predictions as
    the numpy monitor, every step in the kernel."""
    pytest.importorskip("numba")
    ckpt = masked_checkpoint()
    cal = Calibration.from_dict(ckpt.calibration)
    fused = Monitor(BatchMonitor(Scorer(ckpt), cal), backend="fused")
    ref = Monitor(BatchMonitor(Scorer(ckpt), cal), backend="numpy")
    assert fused.backend == "fused" and fused.channel_mask
    ep = generate_oscillators(1, 6.0, "all", seed=34)[0]
    miss = np.zeros(ep.obs.shape[1], bool)
    miss[:2] = True
    checked = []  # the fused monitor's checked path: never taken on good input
    fused._batch.step = lambda *a, _step=fused._batch.step, **k: checked.append(1) or _step(*a, **k)
    for t in range(ep.length):
        m = miss if 100 <= t < 160 else None
        a, b = fused.step(ep.obs[t], ep.actions[t], missing=m), ref.step(ep.obs[t], ep.actions[t], missing=m)
        assert a.t == b.t and a.is_anomaly == b.is_anomaly and a.triggered == b.triggered, t
        assert float(np.abs(a.scores - b.scores).max()) <= 1e-4, t
        np.testing.assert_allclose(a.prediction, b.prediction, rtol=1e-4, atol=1e-4)
    assert not checked  # the missing steps ran in the kernel too


def test_missing_channels_on_a_plain_model_are_a_flagged_verdict():
    ckpt = masked_checkpoint(channel_mask=False)
    mon = Monitor(BatchMonitor(Scorer(ckpt), Calibration.from_dict(ckpt.calibration)), backend="numpy")
    ep = generate_oscillators(1, 1.0, seed=35)[0]
    v = mon.step(ep.obs[0], ep.actions[0], missing=np.ones(ep.obs.shape[1], bool))
    assert v.is_anomaly and "channel masking" in v.data_quality and "--channel-mask" in v.data_quality
    assert not mon.step(ep.obs[0], ep.actions[0], missing=np.zeros(ep.obs.shape[1], bool)).data_quality


def test_exported_masked_model_scores_as_the_numpy_monitor(tmp_path):
    pytest.importorskip("onnxruntime")
    from rapt.export.onnx_graph import export_onnx
    from rapt.monitor.scorer import OnnxScorer

    ckpt = masked_checkpoint()
    path = export_onnx(ckpt, tmp_path / "m.onnx")
    ep = generate_oscillators(2, 3.0, seed=36)
    a = Scorer(ckpt).score_episodes(ep)
    b = OnnxScorer(path).score_episodes(ep)
    for (sa, _, va), (sb, _, vb) in zip(a, b):
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_allclose(sa, sb, atol=1e-3)
