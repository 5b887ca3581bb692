"""A tiny, barely trained monitor: the reliability properties hold for any weights, and it trains
in seconds (the session's ``recon_dir`` takes about a minute on two cores)."""

from __future__ import annotations

import pytest

from rapt.data import Episodes
from rapt.data.synthetic import generate_oscillators


@pytest.fixture(scope="session")
def tiny_episodes() -> Episodes:
    return generate_oscillators(12, 4.0, seed=11)


def _tiny(eps: Episodes, objective: str):
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    cfg = preset("tiny", eps.obs_dim, eps.action_dim, objective=objective)
    ckpt = train_model(
        eps.select(range(6)),
        eps.select(range(6, 8)),
        cfg,
        TrainConfig(max_updates=5, eval_every=100, batch_size=6, seed=0),
        progress=False,
    )
    ckpt, _ = calibrate_checkpoint(ckpt, eps.select(range(8, 12)))
    return ckpt


@pytest.fixture(scope="session")
def tiny_ckpt(tiny_episodes):
    """A reconstruction monitor after 5 updates, calibrated on 4 short nominal episodes."""
    return _tiny(tiny_episodes, "reconstruction")


@pytest.fixture(scope="session")
def tiny_dyn_ckpt(tiny_episodes):
    """The same for the forward-dynamics objective (step needs the action)."""
    return _tiny(tiny_episodes, "forward_dynamics")


@pytest.fixture(scope="session")
def tiny_dir(tiny_ckpt, tmp_path_factory):
    return tiny_ckpt.save(tmp_path_factory.mktemp("tiny") / "ckpt")
