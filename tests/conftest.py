"""Shared fixtures: a small system and a monitor trained on it once per session."""

from __future__ import annotations

import os

# MuJoCo picks its OpenGL backend when it is first imported, which happens while test modules are
# collected (importorskip): choose software rendering before any of them runs.
os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np  # noqa: E402
import pytest

from rapt.data import Episodes
from rapt.data.synthetic import generate_oscillators


@pytest.fixture(scope="session")
def nominal_train() -> Episodes:
    return generate_oscillators(80, 10.0, seed=1)


@pytest.fixture(scope="session")
def nominal_calib() -> Episodes:
    return generate_oscillators(60, 10.0, seed=2)


@pytest.fixture(scope="session")
def test_set() -> Episodes:
    return Episodes.concat([generate_oscillators(40, 10.0, seed=3),
                            generate_oscillators(40, 10.0, "all", seed=4)])


def _train(objective: str, nominal_train: Episodes, nominal_calib: Episodes, updates: int):
    from rapt.data import split_episodes
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    split = split_episodes(nominal_train, (0.8, 0.1, 0.1), seed=0)
    cfg = preset("tiny", nominal_train.obs_dim, nominal_train.action_dim, objective=objective)
    ckpt = train_model(split.train, split.val, cfg,
                       TrainConfig(
                           max_updates=updates, eval_every=100, batch_size=16, seed=0),
                       progress=False)
    ckpt, _ = calibrate_checkpoint(ckpt, nominal_calib)
    return ckpt


@pytest.fixture(scope="session")
def dynamics_ckpt(nominal_train, nominal_calib):
    """A forward-dynamics monitor trained and calibrated on the synthetic system."""
    return _train("forward_dynamics", nominal_train, nominal_calib, updates=1000)


@pytest.fixture(scope="session")
def recon_ckpt(nominal_train, nominal_calib):
    """A briefly trained reconstruction monitor (for parity and runtime tests)."""
    return _train("reconstruction", nominal_train, nominal_calib, updates=100)


@pytest.fixture(scope="session")
def dynamics_dir(dynamics_ckpt, tmp_path_factory):
    return dynamics_ckpt.save(tmp_path_factory.mktemp("ckpt") / "dyn")


@pytest.fixture(scope="session")
def recon_dir(recon_ckpt, tmp_path_factory):
    return recon_ckpt.save(tmp_path_factory.mktemp("ckpt") / "rec")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
