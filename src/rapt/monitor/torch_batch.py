"""Batched monitoring in torch, for vectorised simulators (Isaac Lab style ``(num_envs, D)`` tensors).

The same decisions as :class:`rapt.monitor.BatchMonitor` (numpy), computed on the tensors' device:
observations never leave the GPU. This module imports torch; the deploy runtime does not.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

from rapt._deps import require
from rapt.calibrate.rule import RuleState, decide
from rapt.checkpoint import Checkpoint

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
    cusum: torch.Tensor
    scores: torch.Tensor  # (N, D)
    bad_input: torch.Tensor  # (N,) bool


class TorchBatchMonitor:
    """Monitor ``num_envs`` environments; ``step(obs, actions, reset)`` with tensors on any device."""

    def __init__(self, ckpt: Checkpoint, num_envs: int, device: str | torch.device = "cpu") -> None:
        cal = ckpt.require_calibration()
        ckpt = ckpt.scoring_view()  # a channel-mask model with nothing missing
        self.device = torch.device(device)
        self.num_envs = num_envs
        cfg = ckpt.model
        self.cfg, self.dim_names = cfg, ckpt.dim_names
        self.dynamics = cfg.objective == "forward_dynamics"
        self.net = RaptNet(cfg).to(self.device).eval()
        self.net.load_state_dict({k: torch.from_numpy(v) for k, v in ckpt.weights.items()})
        self.cal = cal
        t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=self.device)  # noqa: E731
        t64 = lambda a: torch.as_tensor(a, dtype=torch.float64, device=self.device)  # noqa: E731
        self.mean, self.std = t(ckpt.obs_norm.mean), t(ckpt.obs_norm.std)
        if self.dynamics:
            self.a_mean, self.a_std = t(ckpt.act_norm.mean), t(ckpt.act_norm.std)
        p = cal.rule()  # the one decision rule, its parameters as float64 tensors on the device
        self.rule = replace(p, local_base=t64(p.local_base), local_den=t64(p.local_den),
                            range_centre=t64(p.range_centre), range_half=t64(p.range_half),
                            cusum_ref=t64(p.cusum_ref), cusum_h=t64(p.cusum_h))  # fmt: skip
        n, d, e = num_envs, cfg.obs_dim, cfg.embed_dim
        z = lambda *s: torch.zeros(*s, device=self.device)  # noqa: E731
        self.h, self.pred_mu, self.pred_lv = z(n, e), z(n, d), z(n, d)
        self.has_pred = torch.zeros(n, dtype=torch.bool, device=self.device)
        self.t = torch.zeros(n, dtype=torch.long, device=self.device)
        self.rule_state = RuleState(
            ring=torch.full((n, p.n), -torch.inf, dtype=torch.float64, device=self.device),
            latched=torch.zeros(n, dtype=torch.bool, device=self.device),
            cusum=torch.zeros((n, d + 1), dtype=torch.float64, device=self.device),
        )

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, num_envs: int, device="cpu") -> TorchBatchMonitor:
        return cls(Checkpoint.load(path), num_envs, device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Reset all environments, or those where ``mask`` (N,) is True."""
        m = slice(None) if mask is None else torch.as_tensor(mask, dtype=torch.bool, device=self.device)
        for buf in (self.h, self.pred_mu, self.pred_lv):
            buf[m] = 0.0
        self.has_pred[m], self.t[m] = False, 0
        self.rule_state.reset(m)

    def clear(self) -> None:
        self.rule_state.latched[:] = False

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
        valid &= keep & (t_before >= self.rule.warmup)
        dec = decide(self.rule, self.rule_state, scores.double(), obs.double(), valid, bad, t_before)
        return TorchVerdict(dec.alarm, dec.risk, dec.local, dec.global_, dec.range_, dec.cusum,
                            scores, bad)
