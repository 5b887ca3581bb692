"""Capacity and regularisation on minutes of data: the train/validation NLL gap and held-out alarms.

    python benchmarks/bench_capacity.py --data synthetic --train-min 1.5 --variants cpu tiny auto
    python benchmarks/bench_capacity.py --data husky --train-min 1.5 --variants cpu auto

The data are split as ``rapt train`` splits them (70 / 15 / 15 % by episode into train,
validation and calibration). Each variant is trained, its gates calibrated on the calibration
split (per-hour, 0.1/h, as ``rapt train`` does), and scored on a separate held-out nominal set:
fresh synthetic episodes (seed 7), or the rest of the log after the training part. Printed per
variant: training and validation NLL (nats per dimension per step, as deployed), the gap, the
cross-validated rate ``rapt train`` prints, and the held-out anomalous-step share and alarm
events per hour. One JSON line per variant.

Variants: a preset name (``tiny``, ``cpu``, ``paper``, ``auto``) with optional ``+key=value``
training overrides, e.g. ``cpu+weight_decay=0.01`` or ``cpu+input_dropout=0.1``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

HUSKY = Path(__file__).resolve().parents[1].parent / "shared/data/real_logs/husky_test1.bag"
HUSKY_MAPPING = """\
rate_hz: 30
max_gap_ms: 250
observation:
- names: gyro_{axis}
  topic: /imu/data
  field: angular_velocity
  group: imu
- names: acc_{axis}
  topic: /imu/data
  field: linear_acceleration
  group: imu
- names: grav_{axis}
  topic: /imu/data
  field: orientation
  convert: gravity_from_quat_xyzw
  group: imu
- names: [odom_vx, odom_wz]
  topic: /husky_velocity_controller/odom
  fields: [twist.twist.linear.x, twist.twist.angular.z]
  kind: command
  group: base
"""


def load(data: str, train_min: float, tmp: Path):
    from rapt.data.synthetic import generate_oscillators

    if data == "synthetic":
        n = max(4, int(round(train_min * 60 / 10 / 0.7)))  # 10-s episodes; 70 % of them train
        return generate_oscillators(n, 10.0, seed=1), generate_oscillators(30, 10.0, seed=7), None
    from rapt.robot_io.train_logs import episodes_from_logs

    m = tmp / "husky.yaml"
    m.write_text(HUSKY_MAPPING)
    end = train_min * 60 / 0.7
    got = episodes_from_logs([HUSKY], str(m), 10.0, None, end)
    rest = episodes_from_logs([HUSKY], str(m), 10.0, end, None)
    return got.episodes, rest.episodes, got.mapping.channel_schema(got.episodes.dim_names)


def run(variant: str, eps, test, schema, objective: str, max_updates: int) -> dict:
    from rapt.calibrate import GateConfig
    from rapt.calibrate.alarms import count_events
    from rapt.cli._train_report import heldout_cv
    from rapt.data import Episodes, split_episodes
    from rapt.model import parameter_count, preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.monitor.scorer import Scorer
    from rapt.train.capacity import train_auto
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    name, *over = variant.split("+")
    kw = {k: float(v) for k, v in (o.split("=") for o in over)}
    for k in ("eval_every", "patience", "max_updates", "batch_size"):
        if k in kw:
            kw[k] = int(kw[k])
    kw.setdefault("max_updates", max_updates)
    cfg = TrainConfig(**kw)
    split = split_episodes(eps, (0.7, 0.15, 0.15), seed=0)
    t0 = time.time()
    if name == "auto":
        ckpt = train_auto(split.train, split.val, objective, cfg, progress=False)
    else:
        model = preset(name, eps.obs_dim, eps.action_dim, objective=objective)
        ckpt = train_model(split.train, split.val, model, cfg, progress=False)
    secs = time.time() - t0
    if schema is not None:
        ckpt = ckpt.with_channels(schema)
    gcfg = GateConfig()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cv = heldout_cv(ckpt, Episodes.concat([split.val, split.calib]), gcfg)
        ckpt, cal = calibrate_checkpoint(ckpt, split.calib, gcfg)
        _, cal_m = calibrate_checkpoint(ckpt, split.calib, GateConfig(use_range=False))
    traces = Scorer(ckpt).score_episodes(test)
    alarm = [r["risk"] > 1.0 for r in cal.stream(traces)]
    model_alarm = [r["risk"] > 1.0 for r in cal_m.stream(traces)]
    steps = sum(a.size for a in alarm)
    gap = max(1, int(round(gcfg.event_gap_s / test.dt)))
    hours = steps * test.dt / 3600
    fit = ckpt.train_config["fit"]
    return {
        "variant": variant, "parameters": parameter_count(ckpt.model),
        "embed_dim": ckpt.model.embed_dim, "n_blocks": ckpt.model.n_blocks,
        "train_min": split.train.n_steps * eps.dt / 60, "updates": ckpt.train_config["updates"],
        "train_nll": round(fit["train_nll"], 3), "val_nll": round(fit["val_nll"], 3),
        "gap": round(fit["gap_nats"], 3), "warned": "warning" in fit,
        "cv_per_hour": round(cv.get("per_hour", float("nan")), 1),
        "cv_anomalous": round(cv.get("anomalous_step_share", float("nan")), 4),
        "test_min": round(hours * 60, 1),
        "test_anomalous": round(float(sum(a.sum() for a in alarm) / steps), 4),
        "test_per_hour": round(sum(count_events(a, gap) for a in alarm) / hours, 1),
        "test_anomalous_no_range": round(float(sum(a.sum() for a in model_alarm) / steps), 4),
        "test_per_hour_no_range": round(sum(count_events(a, gap) for a in model_alarm) / hours, 1),
        "train_s": round(secs, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", choices=["synthetic", "husky"], default="synthetic")
    ap.add_argument("--train-min", type=float, default=1.5)
    ap.add_argument("--objective", default="reconstruction")
    ap.add_argument("--max-updates", type=int, default=2000)
    ap.add_argument("--variants", nargs="+", default=["cpu", "auto"])
    a = ap.parse_args()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        eps, test, schema = load(a.data, a.train_min, Path(tmp))
    for v in a.variants:
        row = run(v, eps, test, schema, a.objective, a.max_updates)
        row["data"] = a.data
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
