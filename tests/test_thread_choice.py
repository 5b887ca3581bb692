"""The thread choice for training, calibration and scoring (rapt._threads): never oversubscribe."""

from __future__ import annotations

import pytest

from rapt._threads import SMALL_MODEL_PARAMS, choose_threads
from rapt.errors import ConfigError

IDLE_ENV: dict[str, str] = {}


def test_a_small_model_gets_one_thread_on_a_busy_two_core_machine():
    assert choose_threads(0, 176_040, env=IDLE_ENV, cpus=2, load=3.5).n == 1


def test_a_large_model_gets_the_free_cores_and_never_more_than_the_machine_has():
    big = SMALL_MODEL_PARAMS * 2
    assert choose_threads(0, big, env=IDLE_ENV, cpus=2, load=3.5).n == 1  # busy: no room
    assert choose_threads(0, big, env=IDLE_ENV, cpus=8, load=3.0).n == 5
    assert choose_threads(0, big, env=IDLE_ENV, cpus=16, load=0.0).n == 16
    assert choose_threads(None, None, env=IDLE_ENV, cpus=4, load=0.2).n == 3  # size unknown


def test_an_explicit_count_wins_over_the_environment_and_the_environment_over_the_rule():
    env = {"RAPT_THREADS": "3", "OMP_NUM_THREADS": "2"}
    assert choose_threads(4, 1000, env=env, cpus=2, load=0.0).n == 4
    got = choose_threads(0, 1000, env=env, cpus=2, load=0.0)
    assert got.n == 3 and "RAPT_THREADS" in got.reason
    assert choose_threads(0, 1000, env={"OMP_NUM_THREADS": "2"}, cpus=2, load=0.0).n == 2


@pytest.mark.parametrize("bad", ["zero", "0", "-2"])
def test_a_bad_thread_variable_is_refused_by_name(bad):
    with pytest.raises(ConfigError, match=f"RAPT_THREADS='{bad}'"):
        choose_threads(0, 1000, env={"RAPT_THREADS": bad})
    with pytest.raises(ConfigError, match="threads=-1"):
        choose_threads(-1, 1000, env=IDLE_ENV)


def test_training_uses_and_records_the_choice(monkeypatch):
    torch = pytest.importorskip("torch")
    from rapt.data import split_episodes
    from rapt.data.synthetic import generate_oscillators
    from rapt.model import preset
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    split = split_episodes(generate_oscillators(6, 2.0, seed=3), (0.5, 0.25, 0.25), seed=0)
    model = preset("micro", split.train.obs_dim)
    cfg = TrainConfig(max_updates=2, eval_every=2, batch_size=2, window=16, burn_in=4)
    before = torch.get_num_threads()
    try:
        monkeypatch.setenv("RAPT_THREADS", "2")
        ck = train_model(split.train, split.val, model, cfg, progress=False)
        assert ck.train_config["threads_used"] == 2 and torch.get_num_threads() == 2
        monkeypatch.delenv("RAPT_THREADS")
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        ck = train_model(split.train, split.val, model, cfg, progress=False)
        assert ck.train_config["threads_used"] == 1 and torch.get_num_threads() == 1
        assert "small model" in ck.train_config["threads_reason"]
    finally:
        torch.set_num_threads(before)
