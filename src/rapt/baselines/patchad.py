"""PatchAD (Zhong et al. 2025, "PatchAD: A Lightweight Patch-based MLP-Mixer for Time Series
Anomaly Detection"), re-implemented from the paper's description on causal windows.

Input at step t: the last ``window`` (32) normalised observations (early steps padded with the
first one), each channel patched on its own as in the paper. For each patch size p in
``patch_sizes`` (2, 4, 8; n = window / p patches):

* **inter-patch view**: each patch's p values embedded to ``d_model`` (tokens = the n patches);
* **intra-patch view**: for each position inside a patch, its n values across patches embedded
  to ``d_model`` (tokens = the p positions);
* each view goes through MLP-Mixer blocks that mix tokens (patches or positions), channels
  (through a ``channel_hidden`` bottleneck) and features, each residual with layer norm;
  a final parameter-free layer norm and a softmax over the ``d_model`` features give a
  distribution per channel and token. The inter view's token of time tau is its patch
  ``tau // p``, the intra view's is the position ``tau % p``.

Training (no reconstruction): the paper's contrastive learning of two views without negative
pairs. With P the inter and N the intra distributions, sg the stop-gradient and
SKL_sg(A -> B) = KL(A || sg B) + KL(sg B || A) (gradient into A only), averaged over scales,
channels and every time step of the window,

    L_cont = SKL_sg(N -> P) + SKL_sg(P -> N)            (the views are pulled together)
    L_proj = SKL_sg(P' -> N) + SKL_sg(N' -> P)          (dual projection constraint)
    L      = (1 - proj_weight) L_cont + proj_weight L_proj     (proj_weight = 0.8)

where P', N' are the distributions of a projection head on each view: each view, projected,
must predict the other view's (stop-gradient) distribution, the predictor-and-stop-gradient
device that keeps two-view learning from degrading to a constant representation. Score at step
t = sum over scales of the symmetric KL between P and N at the window's last time step (which is
in the last patch and at the last in-patch position), mean over channels: high where the two
views of the recent past disagree.

The paper leaves open the sign of the consistency term and how the two terms are weighted.
DCdetector, which PatchAD builds on, uses a push-pull form (N pulled to P, P pushed off N:
L_cont = SKL_sg(N -> P) - SKL_sg(P -> N)), available as ``push=True``. Measured episode AUROC
(peak score), on the synthetic oscillators with sensor faults injected on 4 of 8 sensors (quick
config, seeds 0-2) and on 96-dimensional oscillators with faults on 16 of 64 sensors (full
config, seed 0): pull with ``proj_weight`` 0.8 (the default) 0.70-0.77 and 0.85; pull with 0.5
0.62-0.78 and 0.63; pull with 1.0 (projection terms only) 0.67-0.74 and 0.69; push-pull with 0.5
0.56-0.66 and 0.70; the untrained network 0.65-0.76 on the small set. With the pull form the
nominal discrepancy becomes small (the views agree on nominal data), which is what makes the
disagreement on faulted windows stand out.

Simplifications and choices, against the paper:

* causal windows ending at t, scored only at their last step (the paper scores whole
  non-overlapping windows offline);
* with more than ``channels`` (8) observation dimensions, a learned linear map (no bias) first
  mixes the D dimensions into 8 channels, which are then patched channel by channel (with
  D <= 8, the raw dimensions are used). Channel-independent patching of all 96 G1 dimensions
  makes 350k windows take about 20 minutes to score on one core instead of about a minute;
* each view is one encoder over all scales: the token mixer is per scale (one block-diagonal
  weight, so tokens of different scales never mix), while the layer norms and the channel and
  feature mixers are shared by the scales of a view; the channel mixer has a bottleneck
  (C -> ``channel_hidden`` -> C); one Mixer block per view by default. When scoring, the last
  block mixes tokens and then passes only the last time step's tokens through the (per-token)
  channel and feature mixers, which is exact;
* per-window instance normalisation (the paper's) is off by default
  (``instance_norm=False``): the windows are normalised with the training statistics, and
  removing each window's level and scale hides a sensor bias or scale fault once it fills the
  window; set it True for the paper's behaviour;
* a parameter-free layer norm before the softmax bounds the logits (so the push term of
  ``push=True`` cannot run away; our addition);
* the training loss averages over the window's time steps from per-token terms: time tau pairs
  inter token tau // p with intra token tau % p, every (patch, position) pair exactly once, so
  the mean of KL over time factorises (see ``loss``); equal to expanding to time steps.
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
class PatchADConfig:
    """PatchAD budget.

    Full: 800 updates of 64 windows (51,200 windows drawn with replacement from all training
    steps). Quick: 100 updates of 32 windows, window 16, patch sizes (2, 4), d_model 8.
    """

    window: int = 32
    patch_sizes: tuple[int, ...] = (2, 4, 8)
    channels: int = 8
    """Channels the Mixers see: with more observation dimensions than this, a learned linear
    map (no bias) first mixes the D normalised dimensions into this many; with D <= channels
    the raw dimensions are used, channel by channel, as in the paper."""
    d_model: int = 16
    """Feature width of every token representation (softmax over it)."""
    channel_hidden: int = 16
    """Bottleneck of the channel-mixing MLP."""
    expansion: int = 2
    """Hidden width factor of the token- and feature-mixing MLPs."""
    n_layers: int = 1
    """Mixer blocks per view and scale."""
    proj_weight: float = 0.8
    """Weight of the dual projection constraint in the loss."""
    push: bool = False
    """DCdetector's push-pull form of L_cont (P pushed off N); False pulls both views together
    (see the module docstring)."""
    instance_norm: bool = False
    """Normalise each window per channel (the paper's); off by default (module docstring)."""
    lr: float = 1e-3
    weight_decay: float = 1e-4
    batch_size: int = 64
    updates: int = 800
    grad_clip: float = 1.0
    score_chunk: int = 256
    """Windows per forward pass when scoring."""

    def __post_init__(self) -> None:
        check_config(
            self,
            window=(2, "steps"),
            channels=(1, "channels"),
            d_model=(2, "features"),
            channel_hidden=(1, "width"),
            expansion=(1, "factor"),
            n_layers=(1, "blocks"),
            proj_weight=(0.0, "weight"),
            lr=(0.0, "learning rate"),
            weight_decay=(0.0, "AdamW decay"),
            batch_size=(1, "windows"),
            updates=(0, "optimiser steps"),
            grad_clip=(0.0, "norm"),
            score_chunk=(1, "windows"),
        )
        if not self.patch_sizes:
            raise ConfigError(
                "PatchADConfig.patch_sizes is empty; give at least one, e.g. (2, 4, 8)"
            )
        bad = [p for p in self.patch_sizes if p < 1 or self.window % p]
        if bad:
            raise ConfigError(
                f"PatchADConfig: patch sizes {bad} do not divide window={self.window}; "
                "each patch size must divide the window"
            )
        if self.proj_weight > 1:
            raise ConfigError(f"PatchADConfig.proj_weight={self.proj_weight}; must be in [0, 1]")

    @classmethod
    def quick(cls) -> PatchADConfig:
        return cls(
            window=16, patch_sizes=(2, 4), d_model=8, channel_hidden=8, updates=100, batch_size=32
        )


class PatchADDetector(BaseDetector):
    """PatchAD inter/intra-patch representation discrepancy; see the module docstring.

    Fitted: ``net_`` (:class:`rapt.baselines.nets.PatchAD`, frozen), besides the base's."""

    name = "patchad"
    config_class = PatchADConfig

    def __init__(self, config: PatchADConfig | None = None) -> None:
        super().__init__()
        self.config = config or PatchADConfig()

    def fit(self, train: Episodes, val: Episodes | None = None, seed: int = 0) -> PatchADDetector:
        import torch

        from rapt.baselines.nets import PatchAD
        from rapt.baselines.training import freeze, train_updates

        cfg = self.config
        z = self._prepare_fit(train)
        pool = WindowPool(z, cfg.window)
        rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        net = PatchAD(train.obs_dim, cfg)
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        losses = train_updates(
            net, lambda: net.loss(torch.from_numpy(pool.sample(rng, cfg.batch_size))), opt,
            cfg.updates, cfg.grad_clip,
        )  # fmt: skip
        self.net_ = freeze(net)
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
                    s[a : a + chunk] = self.net_.score(
                        torch.from_numpy(np.ascontiguousarray(win[a : a + chunk]))
                    ).numpy()
                out.append(s)
        return out

    def stream(self) -> PatchADStream:
        norm = self._require_fitted("stream")
        return PatchADStream(norm, self.net_, self.config.window)


class PatchADStream:
    """Per-robot PatchAD scorer: a ring buffer of the window, one forward pass per step."""

    def __init__(self, norm, net, window: int) -> None:
        import torch

        self._torch = torch
        self._norm = ObsNormalizer(norm)
        self._buf = WindowBuffer(window, norm.dim)
        self._tbuf = torch.from_numpy(self._buf.buf)
        self._net, self._w = net, window

    def reset(self) -> None:
        self._buf.reset()

    def step(self, obs: np.ndarray, action: np.ndarray | None = None) -> float:
        first = self._buf.push(self._norm(obs))
        with self._torch.inference_mode():
            return float(self._net.score(self._tbuf[first : first + self._w].unsqueeze(0)))
