"""Configs share one from_dict policy, and a checkpoint written by release 0.1.0 still loads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rapt.checkpoint import Checkpoint
from rapt.errors import ConfigError
from rapt.model import ModelConfig
from rapt.train.config import RUN_RESULT_KEYS, TrainConfig

DATA = Path(__file__).resolve().parents[1] / "data"
RELEASE_0_1_0 = DATA / "checkpoint_v0_1_0"


@pytest.mark.parametrize("cls, d", [(TrainConfig, {"max_updates": 7, "lr": 3e-4}),
                                    (ModelConfig, {"obs_dim": 5, "embed_dim": 16})])  # fmt: skip
def test_from_dict_round_trips(cls, d):
    """from_dict(to_dict()) rebuilds the same config."""
    cfg = cls.from_dict(d)
    assert cls.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("cls, d", [(TrainConfig, {"max_update": 7, "lr": 3e-4, "batchsize": 2}),
                                    (ModelConfig, {"obs_dim": 5, "embed_dims": 16})])  # fmt: skip
def test_unknown_keys_are_refused_by_name(cls, d):
    """A misspelt key raises ConfigError naming it and listing the known keys; nothing is dropped."""
    with pytest.raises(ConfigError, match="unknown .* config keys") as info:
        cls.from_dict(d)
    for k in d:
        if k not in {"lr", "obs_dim"}:
            assert repr(k) in str(info.value)
    assert "known: " in str(info.value)


def test_missing_or_malformed_config_is_a_config_error():
    """A missing required field or a non-mapping is a ConfigError, not a TypeError."""
    with pytest.raises(ConfigError, match="obs_dim"):
        ModelConfig.from_dict({"embed_dim": 16})
    with pytest.raises(ConfigError, match="mapping"):
        TrainConfig.from_dict([("lr", 1e-3)])  # type: ignore[arg-type]


def test_training_record_sets_the_run_results_aside():
    """A checkpoint's training record (config + run results) gives back the config; other keys fail."""
    before = {**TrainConfig(max_updates=9).to_dict(), "device_used": "cpu", "stopped_early": False,
              "updates": 9, "best_val_nll": -1.0}  # fmt: skip
    record = {**before, "threads_used": 1, "threads_reason": "1 thread", "fit": {"gap_nats": 0.1},
              "capacity": {"chosen": "tiny"}, "heldout_cv": {"per_hour": 0.0}}  # fmt: skip
    assert set(RUN_RESULT_KEYS) <= set(record)
    assert TrainConfig.from_record(record) == TrainConfig(max_updates=9)
    before.pop("input_dropout")  # written before the fit report and input dropout existed
    assert TrainConfig.from_record(before) == TrainConfig(max_updates=9)
    with pytest.raises(ConfigError, match="'learning_rate'"):
        TrainConfig.from_record({**record, "learning_rate": 1.0})


def test_checkpoint_written_by_release_0_1_0_loads_and_scores_the_same():
    """The 0.1.0 fixture loads: model and train configs parse, and the numpy scorer gives its scores."""
    from rapt.data import Episodes
    from rapt.monitor.scorer import Scorer

    ckpt = Checkpoint.load(RELEASE_0_1_0)
    assert ckpt.model == ModelConfig(obs_dim=12, action_dim=4, objective="forward_dynamics",
                                     embed_dim=8, n_blocks=1)  # fmt: skip
    assert TrainConfig.from_record(ckpt.train_config).max_updates == 3
    assert ckpt.calibration is not None
    probe = np.load(DATA / "checkpoint_v0_1_0_probe.npz")
    eps = Episodes([probe["obs"]], ckpt.dim_names, [probe["actions"]], ckpt.action_names, dt=ckpt.dt)
    scores, _, valid = Scorer(ckpt).score_episodes(eps)[0]
    np.testing.assert_allclose(scores, probe["scores"], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(valid, probe["valid"])


def test_checkpoint_written_by_release_0_1_0_runs_the_monitor():
    """The 0.1.0 fixture's calibration still drives the streaming monitor."""
    from rapt.monitor import Monitor

    mon = Monitor.from_checkpoint(RELEASE_0_1_0, backend="numpy")
    probe = np.load(DATA / "checkpoint_v0_1_0_probe.npz")
    verdicts = [mon.step(o, a) for o, a in zip(probe["obs"], probe["actions"])]
    assert all(np.isfinite(v.risk) and v.data_quality is None for v in verdicts)
