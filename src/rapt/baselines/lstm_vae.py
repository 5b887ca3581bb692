"""LSTM-VAE (Park et al. 2018, "A multimodal anomaly detector for robot-assisted feeding using an
LSTM-based variational autoencoder"), causal, one latent per step.

    x_t (normalised obs) -> LSTM (unidirectional, state carried from the reset) -> h_t
    h_t -> Linear -> mu_z, log var_z        q(z_t | x_<=t), KL to N(0, I)
    z_t -> MLP (tanh) -> mu_x, log var_x    diagonal Gaussian p(x_t | z_t)

Training maximises the ELBO, sum over dimensions of log p(x_t | z_t) (z_t reparameterised)
minus ``beta`` times KL(q(z_t) || N(0, I)), per step and divided by D, on random windows of
``burn_in + window`` steps run from a zero state: the burn-in only warms the LSTM state (no loss),
and ``start_fraction`` of the windows start at an episode's first step with the loss on every
step, as RAPT trains. Score at step t (Park's reconstruction-based score) = the mean over
dimensions of the negative log-likelihood of x_t under the decoder at the posterior mean
z_t = mu_z.

Simplifications against Park et al.: the decoder is a per-step MLP rather than a second LSTM
(so the stream is one LSTM cell step plus two small MLPs), the prior is N(0, I) rather than
their progress-based prior (there is no task progress variable here), and the score is the
decoder NLL without their state-based threshold (the shared :class:`rapt.baselines.gate.ScoreGate`
sets thresholds for every baseline).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rapt.baselines.base import BaseDetector, ObsNormalizer, check_config
from rapt.data.episodes import Episodes
from rapt.errors import ConfigError


@dataclass(frozen=True)
class LSTMVAEConfig:
    """LSTM-VAE budget.

    Full: 1,500 updates of 32 windows of 32 + 64 steps (3.07 M steps with loss drawn from the
    training episodes). Quick: 120 updates of 16 windows of 16 + 32 steps.
    """

    hidden: int = 64
    """LSTM state width."""
    latent: int = 16
    """Latent z_t width."""
    decoder_hidden: int = 64
    """Width of the decoder MLP's hidden layer."""
    beta: float = 1.0
    """Weight of the KL term (1 = the ELBO)."""
    logvar_min: float = -8.0
    logvar_max: float = 4.0
    """Soft clamp of the decoder log variance (as RAPT's decoder)."""
    burn_in: int = 32
    window: int = 64
    start_fraction: float = 0.1
    """Fraction of training windows that start at an episode's first step (no burn-in)."""
    batch_size: int = 32
    updates: int = 1500
    lr: float = 2e-3
    weight_decay: float = 1e-5
    grad_clip: float = 1.0
    score_batch: int = 64
    """Episodes run together when scoring."""
    score_steps: int = 65_536
    """Padded steps per forward pass when scoring (long episodes go in time chunks)."""

    def __post_init__(self) -> None:
        check_config(
            self,
            hidden=(1, "LSTM width"),
            latent=(1, "latent width"),
            decoder_hidden=(1, "decoder width"),
            beta=(0.0, "KL weight"),
            burn_in=(0, "steps"),
            window=(1, "steps"),
            batch_size=(1, "windows"),
            updates=(0, "optimiser steps"),
            lr=(0.0, "learning rate"),
            weight_decay=(0.0, "AdamW decay"),
            grad_clip=(0.0, "norm"),
            score_batch=(1, "episodes"),
            score_steps=(1, "steps"),
            start_fraction=(0.0, "fraction"),
        )
        if not self.logvar_min < self.logvar_max:
            raise ConfigError("LSTMVAEConfig: logvar_min must be below logvar_max")
        if self.start_fraction > 1:
            raise ConfigError(
                f"LSTMVAEConfig.start_fraction={self.start_fraction}; must be in [0, 1]"
            )

    @classmethod
    def quick(cls) -> LSTMVAEConfig:
        return cls(
            hidden=32,
            latent=8,
            decoder_hidden=32,
            burn_in=16,
            window=32,
            batch_size=16,
            updates=120,
        )


def _sample_windows(z: list[np.ndarray], rng: np.random.Generator, cfg: LSTMVAEConfig):
    """(B, span, D) inputs and (B, span) loss mask; short episodes are zero-padded and masked."""
    span = cfg.burn_in + cfg.window
    lengths = np.array([len(e) for e in z])
    eps = rng.choice(len(z), size=cfg.batch_size, p=lengths / lengths.sum())
    x = np.zeros((cfg.batch_size, span, z[0].shape[1]), np.float32)
    m = np.zeros((cfg.batch_size, span), np.float32)
    for b, e in enumerate(eps):
        n = lengths[e]
        if rng.random() < cfg.start_fraction or n <= span:
            seg = z[e][:span]
            x[b, : len(seg)], m[b, : len(seg)] = seg, 1.0
        else:
            s = int(rng.integers(0, n - span + 1))
            x[b] = z[e][s : s + span]
            m[b, cfg.burn_in :] = 1.0
    return x, m


class LSTMVAEDetector(BaseDetector):
    """Causal LSTM-VAE scored by the decoder NLL at the posterior mean; see the module docstring.

    Fitted: ``net_`` (:class:`rapt.baselines.nets.LSTMVAE`, frozen), besides the base's."""

    name = "lstm_vae"
    config_class = LSTMVAEConfig

    def __init__(self, config: LSTMVAEConfig | None = None) -> None:
        super().__init__()
        self.config = config or LSTMVAEConfig()

    def fit(self, train: Episodes, val: Episodes | None = None, seed: int = 0) -> LSTMVAEDetector:
        import torch

        from rapt.baselines.nets import LSTMVAE
        from rapt.baselines.training import freeze, train_updates
        from rapt.model.network import gaussian_nll

        cfg = self.config
        z = self._prepare_fit(train)
        rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(seed)
        net = LSTMVAE(train.obs_dim, cfg.hidden, cfg.latent, cfg.decoder_hidden, cfg.logvar_min,
                      cfg.logvar_max)  # fmt: skip
        d = train.obs_dim

        def batch_loss():
            xb, mb = _sample_windows(z, rng, cfg)
            x, m = torch.from_numpy(xb), torch.from_numpy(mb)
            h, _ = net.lstm(x)
            mu_z, lv_z = net.to_z(h).chunk(2, dim=-1)
            eps = torch.randn(mu_z.shape, generator=gen)
            mu_x, lv_x = net.decode(mu_z + eps * torch.exp(0.5 * lv_z))
            nll = gaussian_nll(x, mu_x, lv_x).sum(-1)
            kl = 0.5 * (mu_z**2 + lv_z.exp() - 1.0 - lv_z).sum(-1)
            return (((nll + cfg.beta * kl) / d) * m).sum() / m.sum().clamp_min(1.0)

        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, max(cfg.updates, 1), eta_min=0.1 * cfg.lr
        )
        losses = train_updates(net, batch_loss, opt, cfg.updates, cfg.grad_clip, sched)
        self.net_ = freeze(net)
        self._record_fit(losses, val)
        return self

    def score(self, episodes: Episodes) -> list[np.ndarray]:
        import torch

        from rapt.model.network import gaussian_nll

        z = self._normalised(episodes)
        out = [np.empty(len(e), np.float64) for e in z]
        order = np.argsort([len(e) for e in z], kind="stable")
        bs, d = self.config.score_batch, z[0].shape[1]
        with torch.inference_mode():
            for a in range(0, len(order), bs):
                idx = order[a : a + bs]
                t_max = max(len(z[i]) for i in idx)
                span = max(1, self.config.score_steps // len(idx))
                state = None
                for t0 in range(0, t_max, span):  # time chunks, the LSTM state carried over
                    t1 = min(t0 + span, t_max)
                    x = np.zeros((len(idx), t1 - t0, d), np.float32)
                    for b, i in enumerate(idx):  # zero padding after an end never reaches back
                        x[b, : max(0, min(t1, len(z[i])) - t0)] = z[i][t0:t1]
                    xt = torch.from_numpy(x)
                    h, state = self.net_.lstm(xt, state)
                    mu_x, lv_x = self.net_.decode(self.net_.to_z(h)[..., : self.config.latent])
                    s = gaussian_nll(xt, mu_x, lv_x).mean(-1).numpy()
                    for b, i in enumerate(idx):
                        n = max(0, min(t1, len(z[i])) - t0)
                        out[i][t0 : t0 + n] = s[b, :n]
        return out

    def stream(self) -> LSTMVAEStream:
        norm = self._require_fitted("stream")
        return LSTMVAEStream(norm, self.net_, self.config)


class LSTMVAEStream:
    """Per-robot LSTM-VAE scorer: one LSTM cell step per observation, the state kept."""

    def __init__(self, norm, net, cfg: LSTMVAEConfig) -> None:
        import torch

        from rapt.model.network import LOG_2PI

        self._torch = torch
        self._norm = ObsNormalizer(norm)
        self._x = torch.from_numpy(self._norm.out).view(1, -1)
        lstm = net.lstm
        self._cell = torch.nn.LSTMCell(lstm.input_size, lstm.hidden_size, device="meta")
        self._cell.weight_ih, self._cell.weight_hh = lstm.weight_ih_l0, lstm.weight_hh_l0
        self._cell.bias_ih, self._cell.bias_hh = lstm.bias_ih_l0, lstm.bias_hh_l0
        self._net, self._latent, self._log2pi = net, cfg.latent, LOG_2PI
        self._h = torch.zeros(1, lstm.hidden_size)
        self._c = torch.zeros(1, lstm.hidden_size)
        self._state = (self._h, self._c)

    def reset(self) -> None:
        self._h.zero_()
        self._c.zero_()
        self._state = (self._h, self._c)

    def step(self, obs: np.ndarray, action: np.ndarray | None = None) -> float:
        self._norm(obs)  # writes into the buffer self._x views
        torch, net = self._torch, self._net
        with torch.inference_mode():
            h, c = self._cell(self._x, self._state)
            self._state = (h, c)
            mu_z = net.to_z(h)[:, : self._latent]
            mu_x, lv_x = net.decode(mu_z)
            nll = 0.5 * (self._log2pi + lv_x + (self._x - mu_x) ** 2 * torch.exp(-lv_x))
            return float(nll.mean())
