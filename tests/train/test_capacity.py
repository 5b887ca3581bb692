"""Models that fit the data they get: the ``auto`` preset, the overfit warning, and what train
reports first (the cross-validated false-alarm rate over held-out segments)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rapt.errors import ConfigError
from rapt.model.config import AUTO_LADDER, auto_preset, parameter_count, preset
from rapt.train.report import OVERFIT_GAP_NATS, STILL_LEARNING_NATS, fit_report, learning_report

# about 1.7 minutes of training data (10 episodes of 10 s at 50 Hz, 12 dimensions), trained the
# same way for every model: short windows, validation every 25 updates
MINUTES_CFG = dict(max_updates=400, eval_every=25, batch_size=16, window=32, burn_in=8)


def test_auto_picks_a_smaller_model_for_little_data_than_for_lots():
    minutes = auto_preset(5_000, 12)  # 1.7 min at 50 Hz
    hours = auto_preset(500_000, 12)  # 2.8 h
    assert parameter_count(preset(minutes, 12)) < parameter_count(preset(hours, 12))
    assert hours == "cpu" and AUTO_LADDER.index(minutes) < AUTO_LADDER.index("cpu")
    assert auto_preset(10, 12) == AUTO_LADDER[0]  # nothing fits: the smallest
    with pytest.raises(ConfigError, match="auto"):
        preset("auto", 12)


def test_the_fit_report_warns_with_the_numbers_only_above_the_threshold():
    bad = fit_report(-0.71, 4.97, 4200, 0.02, 159_000, 4200 * 20)
    assert bad["gap_nats"] == pytest.approx(5.68)
    for text in ("4.97", "-0.71", "gap 5.7", "1.4 min", "smaller model (--preset micro"):
        assert text in bad["warning"]
    ok = fit_report(-0.5, -0.5 + 0.9 * OVERFIT_GAP_NATS, 4200, 0.02, 13_000, 84_000)
    assert "warning" not in ok


def _history(vals, every=100):
    return [{"update": every * (i + 1), "val_nll": v} for i, v in enumerate(vals)]


def test_a_run_that_ends_while_validation_still_falls_says_so_with_the_numbers():
    # the benchmark's dance monitor at 1500 updates (docs/bench.md): still falling at the end
    falling = _history([0.6, 0.3, 0.2, 0.1, 0.04, -0.01, -0.09, -0.12, -0.2, -0.21, -0.24, -0.27,
                        -0.33, -0.33, -0.35])  # fmt: skip
    rep = learning_report(falling, 1500, stopped_early=False)
    assert rep["val_nll_fall"] == pytest.approx(0.35 - 0.24) and rep["from_update"] == 1100
    for text in ("-0.24 at update 1100", "-0.35 by update 1500", "--max-updates 3000"):
        assert text in rep["note"]
    # a plateau, an early stop, or too few evaluations to tell: no note
    flat = _history([0.6, 0.2, 0.0, -0.1, -0.12, -0.13, -0.13, -0.14])
    assert "note" not in learning_report(flat, 800, stopped_early=False)
    assert learning_report(flat, 800, stopped_early=False)["val_nll_fall"] < STILL_LEARNING_NATS
    assert "note" not in learning_report(falling, 1500, stopped_early=True)
    assert learning_report(_history([0.5, 0.1]), 200, stopped_early=False) is None


def test_a_model_trained_too_briefly_is_reported_as_still_learning(minutes_of_data):
    pytest.importorskip("torch")
    from rapt.cli._train_report import train_summary
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    d = minutes_of_data
    brief = {**MINUTES_CFG, "max_updates": 80, "eval_every": 10}
    ck = train_model(d.train, d.val, preset("tiny", d.train.obs_dim), TrainConfig(**brief),
                     progress=False)  # fmt: skip
    learning = ck.train_config["fit"]["learning"]
    assert learning["val_nll_fall"] > STILL_LEARNING_NATS and "--max-updates 160" in learning["note"]
    assert any("still falling" in line for line in train_summary(ck.train_config, None, None))


@pytest.fixture(scope="module")
def minutes_of_data():
    from rapt.data import split_episodes
    from rapt.data.synthetic import generate_oscillators

    return split_episodes(generate_oscillators(12, 10.0, seed=1), (0.7, 0.15, 0.15), seed=0)


@pytest.fixture(scope="module")
def cpu_on_minutes(minutes_of_data):
    pytest.importorskip("torch")
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    d = minutes_of_data
    return train_model(d.train, d.val, preset("cpu", d.train.obs_dim), TrainConfig(**MINUTES_CFG),
                       progress=False)


@pytest.fixture(scope="module")
def auto_on_minutes(minutes_of_data):
    pytest.importorskip("torch")
    from rapt.train.capacity import train_auto
    from rapt.train.config import TrainConfig

    d = minutes_of_data
    return train_auto(d.train, d.val, "reconstruction", TrainConfig(**MINUTES_CFG), progress=False)


def test_auto_trains_cpu_alone_on_lots_of_data_and_beside_a_data_sized_model_on_minutes():
    from rapt.train.capacity import candidates

    assert candidates(500_000, 12, 0, "reconstruction") == ["cpu"]
    small = candidates(5_000, 12, 0, "reconstruction")
    assert small[0] == "cpu" and len(small) == 2
    assert parameter_count(preset(small[1], 12)) < parameter_count(preset("cpu", 12))


def test_on_minutes_of_data_auto_keeps_the_candidate_with_the_lower_validation_nll(
    cpu_on_minutes, auto_on_minutes
):
    cpu, auto = cpu_on_minutes.train_config, auto_on_minutes.train_config
    tried = auto["capacity"]["candidates"]
    assert [c["preset"] for c in tried] == ["cpu", auto["capacity"]["rule"]]
    assert auto["fit"]["val_nll"] == min(c["val_nll"] for c in tried)
    # its cpu candidate is the cpu run (same data, config and seed): never worse than cpu alone
    assert tried[0]["val_nll"] == pytest.approx(cpu["fit"]["val_nll"], abs=1e-6)
    assert auto["fit"]["val_nll"] <= cpu["fit"]["val_nll"] + 1e-9
    assert auto["capacity"]["chosen"] == min(tried, key=lambda c: c["val_nll"])["preset"]


@pytest.fixture(scope="module")
def tiny_on_more_data():
    pytest.importorskip("torch")
    from rapt.data import split_episodes
    from rapt.data.synthetic import generate_oscillators
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    d = split_episodes(generate_oscillators(40, 10.0, seed=5), (0.7, 0.15, 0.15), seed=0)
    cfg = TrainConfig(max_updates=300, eval_every=50, batch_size=16, window=32, burn_in=8)
    return train_model(d.train, d.val, preset("tiny", d.train.obs_dim), cfg, progress=False)


def test_the_overfit_warning_fires_on_a_memorising_model_and_not_on_a_healthy_one(
    cpu_on_minutes, tiny_on_more_data
):
    over = cpu_on_minutes.train_config["fit"]  # 149k parameters for 60k training values
    assert over["gap_nats"] > OVERFIT_GAP_NATS and "memorised" in over["warning"]
    assert len(over["largest_gaps"]) == 3 and over["largest_gaps"][0]["name"] in over["warning"]
    healthy = tiny_on_more_data.train_config["fit"]  # 14k parameters for 168k training values
    assert healthy["gap_nats"] < OVERFIT_GAP_NATS and "warning" not in healthy


def test_a_checkpoint_written_before_the_fit_report_still_loads(cpu_on_minutes, tmp_path):
    from rapt.checkpoint import Checkpoint
    from rapt.train.config import TrainConfig

    old = {k: v for k, v in cpu_on_minutes.train_config.items()
           if k not in ("fit", "threads_used", "threads_reason", "capacity", "heldout_cv")}
    old.pop("input_dropout")
    ck = Checkpoint.load(cpu_on_minutes.__class__(**{**cpu_on_minutes.__dict__,
                                                     "train_config": old}).save(tmp_path / "old"))
    assert TrainConfig.from_record(ck.train_config).input_dropout == 0.0


def test_train_prints_the_cross_validated_false_alarm_rate_first_and_stores_it(tmp_path):
    pytest.importorskip("torch")
    from rapt.data.synthetic import generate_oscillators

    data = tmp_path / "nominal.npz"
    generate_oscillators(12, 4.0, seed=2).save(data)
    out = tmp_path / "ck"
    r = subprocess.run([sys.executable, "-m", "rapt.cli.main", "train", str(data), "--out", str(out),
                        "--preset", "micro", "--max-updates", "30"],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    after = lines[[i for i, ln in enumerate(lines) if "train" in ln and "/30" in ln][-1] + 1 :]
    assert after[0].startswith("false alarms per hour, cross-validated"), r.stdout
    rec = json.loads((out / "config.json").read_text())["train"]
    cv = rec["heldout_cv"]
    assert cv["pieces"] >= 4 and cv["per_hour_upper"] >= cv["per_hour"] >= 0
    assert f"{cv['per_hour']:.1f}/h" in after[0]
    assert "fit" in rec and rec["threads_used"] >= 1


def test_auto_cannot_resume(tmp_path):
    from rapt.data.synthetic import generate_oscillators

    data = tmp_path / "nominal.npz"
    generate_oscillators(6, 2.0, seed=2).save(data)
    r = subprocess.run([sys.executable, "-m", "rapt.cli.main", "train", str(data), "--out",
                        str(tmp_path / "ck"), "--resume"], capture_output=True, text=True,
                       timeout=300)  # fmt: skip
    assert r.returncode == 2 and "--resume" in r.stderr and "auto" in r.stderr


JACKAL_MAPPING = """\
rate_hz: 50
observation:
- names: gyro_{axis}
  topic: /imu/data
  field: angular_velocity
- names: grav_{axis}
  topic: /imu/data
  field: orientation
  convert: gravity_from_quat_xyzw
- names: [odom_vx, odom_wz]
  topic: /jackal_velocity_controller/odom
  fields: [twist.twist.linear.x, twist.twist.angular.z]
  kind: command
"""


def test_on_20_s_of_a_real_log_auto_keeps_a_small_model_with_a_smaller_gap_than_cpu(tmp_path):
    """The Jackal bag's first 40 s, split as rapt train splits it (20 s of training): cpu
    memorises it, the data-sized model generalises better, and auto keeps the latter."""
    import os
    from pathlib import Path

    pytest.importorskip("torch")
    pytest.importorskip("rosbags")
    real = Path(os.environ.get("RAPT_REAL_LOGS",
                               Path(__file__).resolve().parents[2].parent / "shared/data/real_logs"))
    bag = real / "jackal_test2.bag"
    if not bag.is_file():
        pytest.skip(f"real logs not found in {real} (set RAPT_REAL_LOGS)")
    from rapt.data import split_episodes
    from rapt.robot_io.train_logs import episodes_from_logs
    from rapt.train.capacity import train_auto

    mapping = tmp_path / "jackal.yaml"
    mapping.write_text(JACKAL_MAPPING)
    eps = episodes_from_logs([bag], str(mapping), 10.0, None, 40.0).episodes
    d = split_episodes(eps, (0.7, 0.15, 0.15), seed=0)
    rec = train_auto(d.train, d.val, "reconstruction", progress=False).train_config
    cpu, kept = rec["capacity"]["candidates"][0], rec["fit"]
    assert cpu["preset"] == "cpu" and rec["capacity"]["chosen"] != "cpu"
    assert kept["val_nll"] < cpu["val_nll"]
    assert kept["gap_nats"] < cpu["val_nll"] - cpu["train_nll"]
    assert cpu["val_nll"] - cpu["train_nll"] > OVERFIT_GAP_NATS > kept["gap_nats"]
