"""Scorers hand their results back explicitly and share one small protocol."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rapt.checkpoint import Checkpoint
from rapt.data.normalize import Normalizer
from rapt.model import ModelConfig
from rapt.model.network import RaptNet
from rapt.monitor.scorer import OnnxScorer, Scorer, ScoringBackend, StepScores

D, A = 4, 2


@pytest.fixture(scope="module")
def ckpt() -> Checkpoint:
    torch.manual_seed(0)
    cfg = ModelConfig(obs_dim=D, action_dim=A, objective="forward_dynamics", embed_dim=8, n_blocks=1)
    weights = {k: v.numpy() for k, v in RaptNet(cfg).state_dict().items()}
    unit = lambda n: Normalizer(np.zeros(n, np.float32), np.ones(n, np.float32))  # noqa: E731
    return Checkpoint(cfg, weights, unit(D), [f"d{i}" for i in range(D)], 0.02, unit(A),
                      [f"a{j}" for j in range(A)])  # fmt: skip


def test_step_returns_scores_valid_and_finite(ckpt):
    """step returns (scores, valid, finite); an overflowing stream is not finite and keeps its state."""
    sc = Scorer(ckpt)
    state = sc.init_state(2)
    obs = np.zeros((2, D), np.float32)
    act = np.zeros((2, A), np.float32)
    first = sc.step(obs, act, state)
    assert isinstance(first, StepScores) and first.finite.all() and not first.valid.any()
    h = state.h.copy()
    obs[1] = 3e38  # finite input that overflows inside the network
    with np.errstate(all="ignore"):
        scores, valid, finite = sc.step(obs, act, state)
    assert scores.shape == (2, D) and scores.dtype == np.float32
    assert finite.tolist() == [True, False] and valid.tolist() == [True, False]
    np.testing.assert_array_equal(state.h[1], h[1])
    assert state.t.tolist() == [2, 1]
    assert not hasattr(sc, "last_finite")


def test_numpy_and_onnx_scorers_are_siblings_of_one_protocol(ckpt, tmp_path):
    """Both scorers implement ScoringBackend, name their runtime, and score a step alike."""
    pytest.importorskip("onnxruntime")
    from rapt.export import export_onnx

    onnx = OnnxScorer(export_onnx(ckpt, tmp_path / "m.onnx"))
    numpy = Scorer(ckpt)
    assert not isinstance(onnx, Scorer) and not isinstance(numpy, OnnxScorer)
    for sc, runtime in ((numpy, "numpy"), (onnx, "onnxruntime")):
        assert isinstance(sc, ScoringBackend) and sc.runtime == runtime
    assert numpy.weights is ckpt.weights and onnx.weights is None
    rng = np.random.default_rng(0)
    s_np, s_ox = numpy.init_state(3), onnx.init_state(3)
    for _ in range(4):
        obs, act = rng.normal(size=(3, D)).astype(np.float32), rng.normal(size=(3, A)).astype(np.float32)
        a, b = numpy.step(obs, act, s_np), onnx.step(obs, act, s_ox)
        np.testing.assert_allclose(a.scores, b.scores, atol=1e-4, rtol=1e-4)
        np.testing.assert_array_equal(a.valid, b.valid)
        np.testing.assert_array_equal(a.finite, b.finite)
