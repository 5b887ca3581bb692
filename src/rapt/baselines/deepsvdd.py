"""Deep SVDD (Ruff et al. 2018, one-class objective) on flattened causal windows.

Input at step t: the last ``window`` (16) normalised observations, flattened (16 x D values;
early steps padded with the first observation). A bias-free MLP phi maps it to ``rep_dim``; the
centre c is the mean of the initial network's embeddings of training windows (coordinates
closer than ``eps`` to zero pushed to +-eps, as Ruff et al. do, so the trivial all-zero solution
is not the centre); training minimises the mean squared distance ||phi(x) - c||^2 with weight
decay (Adam's L2 term). Score = ||phi(x) - c||^2. No bias terms and no bounded activations
(LeakyReLU), which is what keeps the hypersphere from collapsing (Ruff et al., Prop. 2-3).

Simplification: no autoencoder pre-training of the weights (Ruff et al. pre-train; the centre
here comes from the randomly initialised network, as the brief and most re-implementations do)
and no batch normalisation.

Implementation: ours, in torch. PyOD's ``DeepSVDD`` (3.x) installs and is deterministic with
``random_state``, but it was not used because (1) it brings numba and llvmlite into the train
extra (2.3 s import) for a 40-line model; (2) the streaming scorer needs the network, scaler
and centre, which PyOD keeps in undocumented attributes (``model_``, ``scaler_``, ``c_``) that
have changed between releases; (3) it seeds torch's global RNG in its constructor, uses its own
StandardScaler instead of RAPT's normaliser, and trains epoch-wise over an in-memory copy of
every sample (80k windows x 1536 values is 0.5 GB), where we draw random windows per update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rapt.baselines.base import (
    BaseDetector,
    ObsNormalizer,
    WindowBuffer,
    WindowPool,
    causal_windows,
    check_config,
)
from rapt.data.episodes import Episodes
from rapt.errors import ConfigError


@dataclass(frozen=True)
class DeepSVDDConfig:
    """Deep SVDD budget.

    Full: 2,000 updates of 256 windows (512,000 windows drawn from all training steps, with
    replacement), centre from 8,192 windows. Quick: 150 updates of 128.
    """

    window: int = 16
    """Steps per input window (W)."""
    hidden: tuple[int, ...] = (256, 64)
    """Hidden widths of the bias-free MLP."""
    rep_dim: int = 32
    """Output (hypersphere) dimension."""
    negative_slope: float = 0.1
    """LeakyReLU slope."""
    lr: float = 1e-3
    weight_decay: float = 5e-7
    """Adam L2 weight decay (Ruff et al. use 0.5e-6)."""
    batch_size: int = 256
    updates: int = 2000
    center_windows: int = 8192
    """Training windows whose initial embeddings define the centre c."""
    eps: float = 0.1
    """Centre coordinates with |c_j| < eps are set to +-eps."""
    score_chunk: int = 8192
    """Windows per forward pass when scoring."""

    def __post_init__(self) -> None:
        check_config(
            self,
            window=(1, "steps"),
            rep_dim=(1, "output width"),
            batch_size=(1, "windows"),
            updates=(0, "optimiser steps"),
            center_windows=(1, "windows"),
            score_chunk=(1, "windows"),
            lr=(0.0, "learning rate"),
            weight_decay=(0.0, "L2"),
            eps=(0.0, "centre margin"),
        )
        if any(h < 1 for h in self.hidden):
            raise ConfigError(f"DeepSVDDConfig.hidden={self.hidden}; every width must be >= 1")

    @classmethod
    def quick(cls) -> DeepSVDDConfig:
        return cls(hidden=(128, 64), updates=150, batch_size=128, center_windows=2048)


class DeepSVDDDetector(BaseDetector):
    """One-class Deep SVDD over flattened windows; see the module docstring.

    Fitted: ``net_`` (phi, frozen) and ``center_`` (c, (rep_dim,)), besides the base's."""

    name = "deepsvdd"
    config_class = DeepSVDDConfig
    _fitted_attrs = ("norm_", "net_", "center_")

    def __init__(self, config: DeepSVDDConfig | None = None) -> None:
        super().__init__()
        self.config = config or DeepSVDDConfig()

    def fit(self, train: Episodes, val: Episodes | None = None, seed: int = 0) -> DeepSVDDDetector:
        import torch

        from rapt.baselines.nets import deepsvdd_mlp
        from rapt.baselines.training import freeze, train_updates

        cfg = self.config
        z = self._prepare_fit(train)
        pool = WindowPool(z, cfg.window)
        rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        in_dim = cfg.window * train.obs_dim
        net = deepsvdd_mlp(in_dim, cfg.hidden, cfg.rep_dim, cfg.negative_slope)
        with torch.no_grad():
            x0 = torch.from_numpy(pool.sample(rng, cfg.center_windows).reshape(-1, in_dim))
            c = net(x0).mean(0)
            small = c.abs() < cfg.eps
            c[small & (c < 0)] = -cfg.eps
            c[small & (c >= 0)] = cfg.eps

        def batch_loss():
            x = torch.from_numpy(pool.sample(rng, cfg.batch_size).reshape(-1, in_dim))
            return ((net(x) - c) ** 2).sum(1).mean()

        opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        losses = train_updates(net, batch_loss, opt, cfg.updates)
        self.net_, self.center_ = freeze(net), c
        self._record_fit(losses, val)
        return self

    def score(self, episodes: Episodes) -> list[np.ndarray]:
        import torch

        z = self._normalised(episodes)
        w, chunk = self.config.window, self.config.score_chunk
        out = []
        with torch.inference_mode():
            for e in z:
                win = causal_windows(e, w)
                s = np.empty(len(e), np.float64)
                for a in range(0, len(e), chunk):
                    x = torch.from_numpy(
                        np.ascontiguousarray(win[a : a + chunk]).reshape(-1, w * e.shape[1])
                    )
                    s[a : a + chunk] = ((self.net_(x) - self.center_) ** 2).sum(1).numpy()
                out.append(s)
        return out

    def stream(self) -> DeepSVDDStream:
        norm = self._require_fitted("stream")
        return DeepSVDDStream(norm, self.net_, self.center_, self.config.window)


class DeepSVDDStream:
    """Per-robot Deep SVDD scorer: a ring buffer of the window, one forward pass per step."""

    def __init__(self, norm, net, center, window: int) -> None:
        import torch
        import torch.nn.functional as F

        self._torch, self._F = torch, F
        self._norm = ObsNormalizer(norm)
        self._buf = WindowBuffer(window, norm.dim)
        self._tbuf = torch.from_numpy(self._buf.buf)
        self._w, self._in = window, window * norm.dim
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        self._weights = [m.weight for m in linears]
        self._slope = next(
            (m.negative_slope for m in net if isinstance(m, torch.nn.LeakyReLU)), 0.0
        )
        self._center = center

    def reset(self) -> None:
        self._buf.reset()

    def step(self, obs: np.ndarray, action: np.ndarray | None = None) -> float:
        first = self._buf.push(self._norm(obs))
        F = self._F
        with self._torch.inference_mode():
            h = self._tbuf[first : first + self._w].reshape(1, self._in)
            for wt in self._weights[:-1]:
                h = F.leaky_relu(F.linear(h, wt), self._slope)
            h = F.linear(h, self._weights[-1]) - self._center
            return float((h * h).sum())
