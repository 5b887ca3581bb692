"""Train and calibrate the G1 walking monitor that ``benchmarks/monitor_in_loop.py`` uses."""

from __future__ import annotations

from pathlib import Path


def train_monitor(out: Path, episodes: int = 140, seed: int = 4813, seconds: float = 20.0,
                  workers: int = 1, channel_mask: bool = False) -> Path:
    """Collect ``episodes`` nominal walks (base ``seed``), train a ``cpu``-preset forward-dynamics
    model on half (10 % validation), calibrate on the other 40 % with warm-up 5, 3-of-5
    persistence and latching; returns the checkpoint directory ``out/checkpoint``. With
    ``channel_mask`` the model is trained with channel groups hidden at random (the
    cross-channel reconstruction of ``ModelConfig.channel_mask``), everything else the same.

    Each stage is reused from ``out`` when present: the walks (``nominal_*.npz``), the trained
    model (``out/model``), so recalibrating is cheap.
    """
    from rapt.calibrate.gates import GateConfig
    from rapt.checkpoint import Checkpoint
    from rapt.data import Episodes, split_episodes
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.sim.collect import collect
    from rapt.sim.sensors import channel_schema
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    out.mkdir(parents=True, exist_ok=True)
    data = out / f"nominal_{episodes}x{seconds:g}s_seed{seed}.npz"
    if data.exists():
        nominal = Episodes.load(data)
    else:
        nominal = collect("velocity", "ppo", episodes=episodes, seconds=seconds, faults="none",
                          workers=workers, seed=seed)  # fmt: skip
        nominal.save(data)
    split = split_episodes(nominal, (0.5, 0.1, 0.4), seed=0)
    if (out / "model").exists():
        ckpt = Checkpoint.load(out / "model")
    else:
        model = preset("cpu", nominal.obs_dim, nominal.action_dim, objective="forward_dynamics",
                       channel_mask=channel_mask)  # fmt: skip
        ckpt = train_model(split.train, split.val, model,
                           TrainConfig(max_updates=2000, eval_every=100, patience=6, threads=1),
                           out_dir=out / "train")  # fmt: skip
        ckpt = ckpt.with_channels(channel_schema("velocity"))
        ckpt.save(out / "model")
    gates = GateConfig(warmup_steps=5, persistence_k=3, persistence_n=5, latch=True)
    ckpt, _ = calibrate_checkpoint(ckpt, split.calib, gates)
    return ckpt.save(out / "checkpoint")
