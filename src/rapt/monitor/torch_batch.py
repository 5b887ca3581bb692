"""Batched monitoring in torch, for vectorised simulators (Isaac Lab style ``(num_envs, D)`` tensors).

The same decisions as :class:`rapt.monitor.BatchMonitor` (numpy), computed on the tensors' device:
observations never leave the GPU. This module imports torch; the deploy runtime does not.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from rapt._deps import require
from rapt.calibrate.gates import Calibration
from rapt.checkpoint import Checkpoint
from rapt.errors import NotFittedError

torch = require("torch", extra="train", purpose="the torch batch monitor")

from rapt.model.network import RaptNet, gaussian_nll  # noqa: E402


@dataclass
class TorchVerdict:
    """Decisions for N environments, tensors on the monitor's device."""

    is_anomaly: torch.Tensor  # (N,) bool
    risk: torch.Tensor  # (N,)
    local: torch.Tensor
    global_: torch.Tensor
    range_: torch.Tensor
    scores: torch.Tensor  # (N, D)
    bad_input: torch.Tensor  # (N,) bool


class TorchBatchMonitor:
    """Monitor ``num_envs`` environments; ``step(obs, actions, reset)`` with tensors on any device."""

    def __init__(self, ckpt: Checkpoint, num_envs: int, device: str | torch.device = "cpu") -> None:
        if ckpt.calibration is None:
            raise NotFittedError("checkpoint is not calibrated; run 'rapt calibrate' first")
        self.device = torch.device(device)
        self.num_envs = num_envs
        cfg = ckpt.model
        self.cfg, self.dim_names = cfg, ckpt.dim_names
        self.dynamics = cfg.objective == "forward_dynamics"
        self.net = RaptNet(cfg).to(self.device).eval()
        self.net.load_state_dict({k: torch.from_numpy(v) for k, v in ckpt.weights.items()})
        cal = Calibration.from_dict(ckpt.calibration)
        self.cal = cal
        t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)  # noqa: E731
        self.mean, self.std = t(ckpt.obs_norm.mean), t(ckpt.obs_norm.std)
        if self.dynamics:
            self.a_mean, self.a_std = t(ckpt.act_norm.mean), t(ckpt.act_norm.std)
        self.l_base, self.l_span = t(cal.local_base), t(cal.local_thr - cal.local_base)
        self.g_base, self.g_span = cal.global_base, cal.global_thr - cal.global_base
        self.r_centre = t(0.5 * (cal.range_hi + cal.range_lo))
        self.r_half = t(0.5 * (cal.range_hi - cal.range_lo))
        self.k, self.n = cal.config.persistence_k, cal.config.persistence_n
        n, d, e = num_envs, cfg.obs_dim, cfg.embed_dim
        z = lambda *s: torch.zeros(*s, device=self.device)  # noqa: E731
        self.h, self.pred_mu, self.pred_lv = z(n, e), z(n, d), z(n, d)
        self.has_pred = torch.zeros(n, dtype=torch.bool, device=self.device)
        self.t = torch.zeros(n, dtype=torch.long, device=self.device)
        self.ring = torch.full((n, self.n), -torch.inf, device=self.device)
        self.latched = torch.zeros(n, dtype=torch.bool, device=self.device)
        self.rows = torch.arange(n, device=self.device)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, num_envs: int, device="cpu") -> TorchBatchMonitor:
        return cls(Checkpoint.load(path), num_envs, device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Reset all environments, or those where ``mask`` (N,) is True."""
        m = slice(None) if mask is None else torch.as_tensor(mask, dtype=torch.bool, device=self.device)
        for buf in (self.h, self.pred_mu, self.pred_lv):
            buf[m] = 0.0
        self.has_pred[m], self.t[m], self.latched[m] = False, 0, False
        self.ring[m] = -torch.inf

    def clear(self) -> None:
        self.latched[:] = False

    @torch.no_grad()
    def step(self, obs: torch.Tensor, actions: torch.Tensor | None = None,
             reset: torch.Tensor | None = None) -> TorchVerdict:
        """obs: (N, D) physical units; actions: (N, A) for forward dynamics; reset: (N,) bool."""
        if reset is not None:
            self.reset(reset)
        obs = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        bad = ~torch.isfinite(obs).all(dim=1)
        if self.dynamics:
            if actions is None:
                actions = torch.full((self.num_envs, self.cfg.action_dim), torch.nan, device=self.device)
            actions = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
            bad |= ~torch.isfinite(actions).all(dim=1)
        safe = torch.where(bad[:, None], self.mean, obs)
        z = (safe - self.mean) / self.std
        x = z
        if self.dynamics:
            safe_a = torch.where(bad[:, None], self.a_mean, actions)
            x = torch.cat([z, (safe_a - self.a_mean) / self.a_std], dim=1)
        mu, lv, h = self.net(x[:, None, :], self.h)
        mu, lv = mu[:, 0], lv[:, 0]
        if self.dynamics:
            scores, valid = gaussian_nll(z, self.pred_mu, self.pred_lv), self.has_pred.clone()
        else:
            scores, valid = gaussian_nll(z, mu, lv), torch.ones_like(bad)
        finite = torch.isfinite(h).all(1) & torch.isfinite(mu).all(1) & torch.isfinite(scores).all(1)
        bad |= ~finite
        keep = ~bad
        self.h[keep] = h[keep]
        if self.dynamics:
            self.pred_mu[keep], self.pred_lv[keep] = mu[keep], lv[keep]
            self.has_pred |= keep
        t_before = self.t.clone()
        self.t += keep.long()
        valid &= keep & (t_before >= self.cal.config.warmup_steps)
        scale = self.cal.risk_scale
        local = ((scores - self.l_base) / self.l_span).amax(dim=1)
        glob = (scores.mean(dim=1) - self.g_base) / self.g_span
        rng = (obs - self.r_centre).abs() / self.r_half
        rng = torch.where(bad[:, None], 0.0, rng).amax(dim=1) if self.cal.config.use_range else torch.zeros_like(local)
        local = torch.where(valid, local, 0.0) / scale
        glob = torch.where(valid, glob, 0.0) / scale
        risk = torch.maximum(torch.maximum(local, glob), rng / scale)
        if self.n > 1:
            self.ring[self.rows, t_before % self.n] = torch.where(bad, -torch.inf, risk)
            risk = torch.kthvalue(self.ring, self.n - self.k + 1, dim=1).values
        risk = torch.where(bad | torch.isnan(risk), torch.inf, risk)
        alarm = (risk > 1.0) | bad | self.latched
        if self.cal.config.latch:
            self.latched |= alarm
        return TorchVerdict(alarm, risk, local, glob, rng / scale, scores, bad)
