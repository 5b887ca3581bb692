"""Training configuration."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from rapt._config import config_from_dict
from rapt.errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    """How the network is fitted to nominal episodes.

    Windows: each update draws ``batch_size`` windows of ``burn_in + window`` steps from the
    training episodes and starts the GRU from zero. The first ``burn_in`` steps only warm the
    hidden state (no loss) so that the loss is taken on states like those met in deployment,
    where the monitor has run since reset; windows that start at step 0 keep the loss on every
    step, since a zero state is then exact. This avoids carrying state across shuffled batches
    (which would tie the batch order to the episode order) at the cost of burn-in compute.
    """

    max_updates: int = 2000
    """Upper bound on optimiser updates."""
    batch_size: int = 32
    """Windows per update."""
    window: int = 64
    """Steps per window on which the loss is taken."""
    burn_in: int = 32
    """Steps before each window that only warm the hidden state."""
    start_fraction: float = 0.1
    """Fraction of windows that start at an episode's first step."""
    lr: float = 1e-3
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    input_noise: float = 0.05
    """Std of Gaussian noise added to the normalised input (denoising)."""
    input_dropout: float = 0.0
    """Probability of zeroing each normalised input value during training (inverted dropout on
    the input; the network itself has no dropout layers, so the deployed model is unchanged)."""
    mask_prob: float = 0.5
    """With a ``channel_mask`` model: the fraction of training windows in which a channel group
    is hidden from a random step on (:mod:`rapt.train.masking`); ignored otherwise."""
    mask_drift: float = 0.05
    """A hidden channel's input drifts from the truth as a random walk with this step
    (normalised units per step), standing in for the open-loop prediction it is fed in
    deployment."""
    eval_every: int = 100
    """Updates between validation passes."""
    patience: int = 5
    """Validation passes without improvement before stopping early."""
    seed: int = 0
    threads: int = 0
    """torch intra-op threads; 0 lets :func:`rapt._threads.choose_threads` choose (``RAPT_THREADS``
    or ``OMP_NUM_THREADS`` where set, one thread for a small model)."""
    device: str = "auto"
    """``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``."""
    amp: bool = True
    """bfloat16 autocast on CUDA (the loss stays float32); ignored on CPU."""
    val_fraction: float = 0.15
    calib_fraction: float = 0.15

    def __post_init__(self) -> None:
        for name in ("max_updates", "batch_size", "window", "eval_every", "patience"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)}; must be >= 1")
        if self.burn_in < 0:
            raise ConfigError(f"burn_in={self.burn_in}; must be >= 0")
        if not 0 <= self.start_fraction <= 1:
            raise ConfigError(f"start_fraction={self.start_fraction}; must be in [0, 1]")
        if self.lr <= 0:
            raise ConfigError(f"lr={self.lr}; must be > 0")
        if self.threads < 0:
            raise ConfigError(f"threads={self.threads}; use 0 (let rapt choose) or a count >= 1")
        if not 0.0 <= self.input_dropout < 1.0:
            raise ConfigError(f"input_dropout={self.input_dropout}; must be in [0, 1), e.g. 0.1")
        if not (math.isfinite(self.mask_drift) and self.mask_drift >= 0):
            raise ConfigError(f"mask_drift={self.mask_drift}; must be a finite number >= 0")
        if not 0.0 <= self.mask_prob <= 1.0:
            raise ConfigError(f"mask_prob={self.mask_prob}; must be in [0, 1], e.g. 0.5")
        if self.input_noise < 0 or self.weight_decay < 0:
            raise ConfigError(f"input_noise={self.input_noise}, weight_decay={self.weight_decay}; "
                              "must be >= 0")
        if not (0 < self.val_fraction < 1 and 0 < self.calib_fraction < 1):
            raise ConfigError("val_fraction and calib_fraction must be in (0, 1)")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> TrainConfig:
        """The config from :meth:`to_dict`'s output; unknown keys raise a :class:`ConfigError`."""
        return config_from_dict(TrainConfig, d, "train config")

    @staticmethod
    def from_record(record: dict[str, Any]) -> TrainConfig:
        """The config from a checkpoint's training record (``Checkpoint.train_config``): the
        config's fields plus the run's results (:data:`RUN_RESULT_KEYS`), which are set aside;
        any other key is refused as in :meth:`from_dict`."""
        return TrainConfig.from_dict({k: v for k, v in record.items() if k not in RUN_RESULT_KEYS})


RUN_RESULT_KEYS = ("device_used", "stopped_early", "updates", "best_val_nll", "threads_used",
                   "threads_reason", "fit", "capacity", "heldout_cv")
"""What ``train_model`` (and ``rapt train``) record next to the config in a checkpoint's ``train``
entry. Checkpoints written before ``threads_used``, ``fit``, ``capacity`` and ``heldout_cv`` lack them."""
