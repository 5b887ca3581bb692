"""Training: early stopping restores the best weights, and an interrupted run resumes exactly."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.data import split_episodes
from rapt.data.synthetic import generate_oscillators
from rapt.errors import DataError
from rapt.model import preset
from rapt.train.config import TrainConfig
from rapt.train.trainer import train_model


@pytest.fixture(scope="module")
def small_split():
    return split_episodes(generate_oscillators(12, 3.0, seed=11), (0.7, 0.15, 0.15), seed=0)


def _cfg(**kw) -> TrainConfig:
    return TrainConfig(batch_size=8, window=32, burn_in=8, eval_every=10, **kw)


def test_resumed_run_equals_uninterrupted_run(tmp_path, small_split):
    """Stopping after 20 updates and resuming to 40 gives the same weights as 40 in one go."""
    model = preset("tiny", small_split.train.obs_dim, small_split.train.action_dim)
    full = train_model(small_split.train, small_split.val, model, _cfg(max_updates=40, patience=99),
                       progress=False)
    train_model(small_split.train, small_split.val, model, _cfg(max_updates=20, patience=99),
                out_dir=tmp_path, progress=False)
    resumed = train_model(small_split.train, small_split.val, model,
                          _cfg(max_updates=40, patience=99), out_dir=tmp_path, resume=True,
                          progress=False)
    assert [h["update"] for h in resumed.history] == [10, 20, 30, 40]
    for k, v in full.weights.items():
        np.testing.assert_allclose(resumed.weights[k], v, rtol=1e-5, atol=1e-6, err_msg=k)


def test_training_lowers_validation_nll_and_keeps_the_best(small_split):
    model = preset("tiny", small_split.train.obs_dim, small_split.train.action_dim)
    ck = train_model(small_split.train, small_split.val, model, _cfg(max_updates=60), progress=False)
    vals = [h["val_nll"] for h in ck.history]
    assert vals[-1] < vals[0]
    assert ck.train_config["best_val_nll"] == pytest.approx(min(vals))


def test_non_finite_training_data_is_refused(small_split):
    from dataclasses import replace

    obs = [o.copy() for o in small_split.train.obs]
    obs[0][3, 2] = np.inf
    bad = replace(small_split.train, obs=obs)
    model = preset("tiny", bad.obs_dim, bad.action_dim)
    with pytest.raises(DataError, match="non-finite"):
        train_model(bad, small_split.val, model, _cfg(max_updates=5), progress=False)


def test_fine_tuning_starts_from_the_checkpoint_and_keeps_its_normalisation(small_split):
    from dataclasses import replace

    from rapt.errors import ConfigError

    model = preset("tiny", small_split.train.obs_dim, small_split.train.action_dim)
    trained = train_model(small_split.train, small_split.val, model, _cfg(max_updates=150, patience=99),
                          progress=False)  # fmt: skip
    # another robot: the same channels, each read at 1.05 times the scale and offset by 0.05
    def other(eps):
        return replace(eps, obs=[1.05 * o + 0.05 for o in eps.obs])

    fresh = train_model(other(small_split.calib), other(small_split.val), model,
                        _cfg(max_updates=10, patience=99), progress=False)  # fmt: skip
    tuned = train_model(other(small_split.calib), other(small_split.val), model,
                        _cfg(max_updates=10, patience=99), progress=False, init=trained)  # fmt: skip
    np.testing.assert_array_equal(tuned.obs_norm.mean, trained.obs_norm.mean)  # scores stay on its scale
    assert not np.allclose(fresh.obs_norm.mean, trained.obs_norm.mean)
    # ten updates from the trained weights are far ahead of ten from scratch
    assert tuned.history[0]["val_nll"] < fresh.history[0]["val_nll"] - 0.3
    # a fine-tuning that only makes validation worse hands the checkpoint back unchanged
    wrecked = train_model(other(small_split.calib), other(small_split.val), model,
                          _cfg(max_updates=10, patience=99, lr=5.0), progress=False, init=trained)  # fmt: skip
    assert wrecked.history[-1]["val_nll"] > wrecked.train_config["best_val_nll"]
    for k, v in trained.weights.items():
        np.testing.assert_array_equal(wrecked.weights[k], v, err_msg=k)
    with pytest.raises(ConfigError, match="fine-tuning needs the checkpoint's own model"):
        train_model(other(small_split.calib), small_split.val, preset("small", small_split.train.obs_dim,
                    small_split.train.action_dim), _cfg(max_updates=10), progress=False, init=trained)  # fmt: skip
