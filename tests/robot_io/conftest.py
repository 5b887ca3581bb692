"""G1 simulator episodes and a tiny forward-dynamics monitor trained on them, once per session."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("mcap_ros2")

CLI = "from rapt.cli.main import app; app()"


def rapt(*args) -> subprocess.CompletedProcess:
    """Run the CLI in a subprocess."""
    return subprocess.run(
        [sys.executable, "-c", CLI, *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="session")
def g1_nominal():
    pytest.importorskip("mujoco")
    from rapt.sim.collect import collect

    return collect(
        task="velocity",
        policy="ppo",
        episodes=6,
        seconds=4.0,
        faults="none",
        workers=1,
        seed=11,
        progress=False,
    )


@pytest.fixture(scope="session")
def g1_faulted():
    from rapt.sim.collect import collect

    return collect(
        task="velocity",
        policy="ppo",
        episodes=1,
        seconds=4.0,
        faults="sensor_bias",
        workers=1,
        seed=12,
        progress=False,
    )


@pytest.fixture(scope="session")
def g1_ckpt_dir(g1_nominal, tmp_path_factory):
    """A tiny monitor: 30 updates on 4 episodes, calibrated (envelope) on all 6."""
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    cfg = preset("tiny", g1_nominal.obs_dim, g1_nominal.action_dim, objective="forward_dynamics")
    ckpt = train_model(
        g1_nominal.select([0, 1, 2, 3]),
        g1_nominal.select([4]),
        cfg,
        TrainConfig(max_updates=30, eval_every=30, batch_size=8, window=32, burn_in=8, seed=0),
        progress=False,
    )
    ckpt, _ = calibrate_checkpoint(ckpt, g1_nominal)
    return ckpt.save(tmp_path_factory.mktemp("g1") / "ckpt")


@pytest.fixture(scope="session")
def osc_ckpt_dir(tmp_path_factory):
    """A briefly trained forward-dynamics monitor on the synthetic oscillators (12 dims)."""
    from rapt.data.synthetic import generate_oscillators
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    train = generate_oscillators(24, 10.0, seed=1)
    cfg = preset("tiny", train.obs_dim, train.action_dim, objective="forward_dynamics")
    ckpt = train_model(
        train.select(range(20)),
        train.select(range(20, 24)),
        cfg,
        TrainConfig(max_updates=40, eval_every=40, batch_size=8, window=32, burn_in=8, seed=0),
        progress=False,
    )
    ckpt, _ = calibrate_checkpoint(ckpt, generate_oscillators(20, 10.0, seed=2))
    return ckpt.save(tmp_path_factory.mktemp("osc") / "ckpt")
