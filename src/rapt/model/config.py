"""The network's configuration and presets (torch-free: the runtime reads it too)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from rapt._config import config_from_dict
from rapt.errors import ConfigError
from rapt.model.spec import Architecture

Objective = Literal["reconstruction", "forward_dynamics"]
OBJECTIVES = ("reconstruction", "forward_dynamics")


@dataclass(frozen=True)
class ModelConfig:
    """Residual state encoder -> GRU -> latent bottleneck -> residual decoder -> Gaussian head."""

    obs_dim: int
    """D, number of observation dimensions."""
    action_dim: int = 0
    """A, number of action dimensions (needed by the forward-dynamics objective)."""
    objective: Objective = "reconstruction"
    """``reconstruction`` scores o_t from o_<=t; ``forward_dynamics`` predicts o_t from (o_<t, a_<t)."""
    embed_dim: int = 256
    """Width of the encoder, GRU and decoder."""
    n_blocks: int = 4
    """Residual MLP blocks on each side of the GRU."""
    latent_compression: float = 0.25
    """Fraction of the width removed by the bottleneck: latent = round(embed_dim * (1 - c))."""
    residual: bool = True
    """Skip connections in the blocks (off only for the ablation)."""
    recurrent: bool = True
    """GRU temporal bridge; off replaces it by a per-step layer (ablation)."""
    probabilistic: bool = True
    """Predict the variance; off fixes log_var = 0, so the NLL is half the squared error plus a
    constant and training is plain squared-error regression (ablation)."""
    logvar_min: float = -8.0
    """Soft lower clamp of the predicted log-variance (normalised units)."""
    logvar_max: float = 4.0
    """Soft upper clamp of the predicted log-variance."""
    channel_mask: bool = False
    """Channel masking (cross-channel reconstruction): the input gains a mask indicator per
    observation dimension, and training hides random channel groups (``TrainConfig.mask_prob``,
    :mod:`rapt.train.masking`), so that a channel marked missing, fed the monitor's own
    prediction, is corrected from the other channels instead of drifting with its own past.
    With nothing missing the indicator is zero and the model is an ordinary one
    (:func:`scoring_view`): every backend scores it."""

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ConfigError(f"objective={self.objective!r}; choose one of {OBJECTIVES}")
        if self.obs_dim < 1:
            raise ConfigError(f"obs_dim={self.obs_dim}; need at least one observation dimension")
        if self.objective == "forward_dynamics" and self.action_dim < 1:
            raise ConfigError(
                "objective='forward_dynamics' needs actions (action_dim=0); record actions or use "
                "objective='reconstruction'"
            )
        if self.embed_dim < 4 or self.n_blocks < 0:
            raise ConfigError(f"embed_dim={self.embed_dim}, n_blocks={self.n_blocks} are too small")
        if not 0.0 <= self.latent_compression < 1.0:
            raise ConfigError(f"latent_compression={self.latent_compression}; must be in [0, 1)")
        if not self.logvar_min < self.logvar_max:
            raise ConfigError("logvar_min must be below logvar_max")

    @property
    def latent_dim(self) -> int:
        return max(1, round(self.embed_dim * (1.0 - self.latent_compression)))

    @property
    def input_dim(self) -> int:
        """Width of the network input x_t: normalised obs, plus normalised action for dynamics,
        plus the mask indicator (one per observation dimension) with ``channel_mask``."""
        return self.scored_input_dim + (self.obs_dim if self.channel_mask else 0)

    @property
    def scored_input_dim(self) -> int:
        """Width of the input without the mask indicator (what scoring feeds)."""
        return self.obs_dim + (self.action_dim if self.objective == "forward_dynamics" else 0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ModelConfig:
        """The config from :meth:`to_dict`'s output; unknown keys raise a :class:`ConfigError`."""
        return config_from_dict(ModelConfig, d, "model config")


PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"embed_dim": 256, "n_blocks": 4, "latent_compression": 0.25},
    "cpu": {"embed_dim": 96, "n_blocks": 2, "latent_compression": 0.25},
    "small": {"embed_dim": 64, "n_blocks": 1, "latent_compression": 0.25},
    "tiny": {"embed_dim": 32, "n_blocks": 1, "latent_compression": 0.25},
    "micro": {"embed_dim": 16, "n_blocks": 1, "latent_compression": 0.25},
}

AUTO = "auto"
"""The preset chosen from the amount of training data (:func:`auto_preset`)."""

AUTO_LADDER = ("micro", "tiny", "small", "cpu")
"""What ``auto`` chooses from, smallest first. ``paper`` is never chosen automatically: on a CPU
it trains about ten times slower than ``cpu``; name it where there are hours of data and a GPU."""

VALUES_PER_PARAMETER = 2.0
"""``auto``: at least this many training values (steps x observation dimensions) per parameter."""


def auto_preset(train_steps: int, obs_dim: int, action_dim: int = 0,
                objective: Objective = "reconstruction") -> str:  # fmt: skip
    """The largest preset of :data:`AUTO_LADDER` with at most ``train_steps * obs_dim /
    VALUES_PER_PARAMETER`` parameters (the smallest when none fits)."""
    if train_steps < 1:
        raise ConfigError(f"train_steps={train_steps}; auto needs training data to size the model")
    budget = train_steps * obs_dim / VALUES_PER_PARAMETER
    chosen = AUTO_LADDER[0]
    for name in AUTO_LADDER:
        if parameter_count(preset(name, obs_dim, action_dim, objective=objective)) <= budget:
            chosen = name
    return chosen


def preset(name: str, obs_dim: int, action_dim: int = 0, **overrides: Any) -> ModelConfig:
    """A named preset (``paper``, ``cpu``, ``small``, ``tiny``, ``micro``) for the given data
    shape; ``auto`` is sized from the data by :func:`auto_preset` (the trainer resolves it)."""
    if name == AUTO:
        raise ConfigError("preset 'auto' is sized from the training data: call "
                          "rapt.model.config.auto_preset(train_steps, obs_dim, action_dim) or "
                          "rapt.train.capacity.train_auto(train, val, objective)")  # fmt: skip
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}, {AUTO}")
    return ModelConfig(obs_dim=obs_dim, action_dim=action_dim, **{**PRESETS[name], **overrides})


def scoring_view(cfg: ModelConfig, weights: dict[str, Any]) -> tuple[ModelConfig, dict[str, Any]]:
    """The plain model a ``channel_mask`` model is when no channel is missing: the mask
    indicator's input columns are dropped (they multiply zeros), so the numpy, fused, ONNX and
    torch backends score it unchanged. A model without ``channel_mask`` comes back as it is."""
    if not cfg.channel_mask:
        return cfg, weights
    plain = ModelConfig.from_dict({**cfg.to_dict(), "channel_mask": False})
    w = dict(weights)
    w["inp.weight"] = w["inp.weight"][:, : cfg.scored_input_dim]
    return plain, w


def parameter_count(cfg: ModelConfig) -> int:
    """Number of trainable parameters, computed from the architecture alone."""
    return Architecture(cfg).parameter_count()
