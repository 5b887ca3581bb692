"""The ``auto`` preset: a model sized to the data it gets, chosen on held-out segments.

1. The data rule (:func:`rapt.model.config.auto_preset`) takes the largest preset of the ladder
   ``micro < tiny < small < cpu`` with at most one parameter per
   :data:`~rapt.model.config.VALUES_PER_PARAMETER` training values (steps x dimensions).
2. Validation: when that preset is smaller than ``cpu``, both it and ``cpu`` are trained (early
   stopping on the validation episodes) and the one with the lower validation NLL is kept. On
   enough data (the rule gives ``cpu``) only ``cpu`` trains, as before ``auto`` existed. The
   smaller candidate costs a fraction of ``cpu``'s training.
3. On little data (under :data:`SMALL_DATA_MINUTES` of training episodes) the regularisation
   measured to help there is switched on (:data:`SMALL_DATA_TRAINING`), unless the caller set
   those fields away from their defaults.

The checkpoint's training record gets ``capacity``: the rule's budget, every candidate's size and
validation NLL, and the one kept. docs/core.md has the measurements behind the numbers.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.model.config import (
    AUTO_LADDER,
    VALUES_PER_PARAMETER,
    Objective,
    auto_preset,
    parameter_count,
    preset,
)
from rapt.train.config import TrainConfig

SMALL_DATA_MINUTES = 10.0
"""Training data shorter than this gets :data:`SMALL_DATA_TRAINING`."""

SMALL_DATA_TRAINING: dict[str, Any] = {"eval_every": 25}
"""Training settings ``auto`` uses on small data (measured in docs/core.md): validation every 25
updates so early stopping restores weights from before the model starts memorising."""


def candidates(train_steps: int, obs_dim: int, action_dim: int, objective: Objective) -> list[str]:
    """The presets ``auto`` trains, largest first: ``cpu`` (the top of :data:`AUTO_LADDER`), and
    the data rule's choice when it is smaller.

    Measured on 1.8 min of data (docs/core.md), ``cpu`` had the lower validation NLL on both the
    synthetic system and the Husky log, so the data rule alone would have chosen worse models; it
    proposes the small candidate and validation decides."""
    rule = auto_preset(train_steps, obs_dim, action_dim, objective)
    return [AUTO_LADDER[-1]] + ([rule] if rule != AUTO_LADDER[-1] else [])


def small_data_config(cfg: TrainConfig, train: Episodes) -> tuple[TrainConfig, dict[str, Any]]:
    """``cfg`` with :data:`SMALL_DATA_TRAINING` applied to fields left at their defaults, when
    ``train`` is small data; returns the config and what was changed."""
    if train.n_steps * train.dt / 60.0 >= SMALL_DATA_MINUTES:
        return cfg, {}
    default = {f.name: f.default for f in fields(TrainConfig)}
    change = {k: v for k, v in SMALL_DATA_TRAINING.items() if getattr(cfg, k) == default[k]}
    return replace(cfg, **change), change


def train_auto(
    train: Episodes,
    val: Episodes,
    objective: Objective = "reconstruction",
    cfg: TrainConfig | None = None,
    out_dir: str | Path | None = None,
    progress: bool = True,
    on_candidate=None,
    channel_mask: bool = False,
) -> Checkpoint:
    """Train the ``auto`` candidates and return the checkpoint with the lowest validation NLL.

    ``on_candidate(name, n_parameters)`` is called before each candidate trains (the CLI prints
    it). ``out_dir``'s resumable state is kept for the last candidate only, so ``--resume`` is not
    offered with ``auto``. ``channel_mask``: every candidate is trained with channel masking
    (``ModelConfig.channel_mask``).
    """
    from rapt.train.trainer import train_model

    cfg = cfg or TrainConfig()
    steps = train.n_steps - (len(train) if objective == "forward_dynamics" else 0)
    cfg, changed = small_data_config(cfg, train)
    tried, best = [], None
    for name in candidates(steps, train.obs_dim, train.action_dim, objective):
        model = preset(name, train.obs_dim, train.action_dim, objective=objective,
                       channel_mask=channel_mask)  # fmt: skip
        n = parameter_count(model)
        if on_candidate is not None:
            on_candidate(name, n)
        ckpt = train_model(train, val, model, cfg, out_dir=None, progress=progress)
        fit = ckpt.train_config["fit"]
        tried.append({"preset": name, "parameters": n, "val_nll": fit["val_nll"],
                      "train_nll": fit["train_nll"], "updates": ckpt.train_config["updates"]})
        if best is None or fit["val_nll"] < best[1].train_config["fit"]["val_nll"]:
            best = (name, ckpt)
    assert best is not None
    name, ckpt = best
    capacity = {
        "preset": "auto",
        "chosen": name,
        "rule": auto_preset(steps, train.obs_dim, train.action_dim, objective),
        "train_values": steps * train.obs_dim,
        "values_per_parameter": VALUES_PER_PARAMETER,
        "candidates": tried,
        "small_data_settings": changed,
    }
    ckpt.train_config["capacity"] = capacity
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    return ckpt
