"""The trainable network in torch, built from the architecture spec (:mod:`rapt.model.spec`).

The torch-free runtime (:mod:`rapt.monitor.runtime`), the fused kernel and the ONNX builder read
the same spec; the state dict's keys and shapes are checked against it when the module is built.

One step, batch B (``x`` is the normalised network input, ``h`` the recurrent state)::

    x (B, I) -> Linear -> [x + W2 silu(W1 LN(x))] * n_blocks            residual state encoder
             -> GRUCell(h) -> h' (B, E)                                    temporal bridge
             -> silu(Linear E->L) -> Linear L->E                            latent bottleneck
             -> [y + W2 silu(W1 LN(y))] * n_blocks -> LN -> Linear E->2D   residual decoder + head
             -> mu (B, D), log_var (B, D) softly clamped to [logvar_min, logvar_max]
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from rapt.model import spec
from rapt.model.config import ModelConfig

LOG_2PI = math.log(2 * math.pi)



def _identity(y: torch.Tensor) -> torch.Tensor:
    return y


_ACTIVATIONS = {"none": _identity, "silu": F.silu, "tanh": torch.tanh}


def _linear(layer: spec.Linear) -> nn.Linear:
    return nn.Linear(layer.n_in, layer.n_out)


class ResBlock(nn.Module):
    def __init__(self, block: spec.ResBlock) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(block.norm.dim, eps=block.norm.eps)
        self.fc1 = _linear(block.fc1)
        self.fc2 = _linear(block.fc2)
        self.act1, self.act2 = _ACTIVATIONS[block.fc1.activation], _ACTIVATIONS[block.fc2.activation]
        self.residual = block.residual

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.act2(self.fc2(self.act1(self.fc1(self.norm(x)))))
        return x + y if self.residual else y


def soft_clamp(x: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    """Clamp that keeps a gradient: hi - softplus(hi - x), then lo + softplus(. - lo)."""
    x = hi - F.softplus(hi - x)
    return lo + F.softplus(x - lo)


class RaptNet(nn.Module):
    """Probabilistic recurrent trajectory model. ``forward`` runs a (B, T, I) sequence."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.arch = arch = spec.Architecture(cfg)
        self.inp = _linear(arch.inp)
        self.enc = nn.ModuleList([ResBlock(b) for b in arch.enc])
        bridge = arch.bridge
        self.gru = nn.GRU(bridge.dim, bridge.dim, batch_first=True) if cfg.recurrent else None
        self.bridge = None if cfg.recurrent else _linear(bridge)
        self.to_latent = _linear(arch.to_latent)
        self.from_latent = _linear(arch.from_latent)
        self.dec = nn.ModuleList([ResBlock(b) for b in arch.dec])
        self.out_norm = nn.LayerNorm(arch.out_norm.dim, eps=arch.out_norm.eps)
        self.head = _linear(arch.head)
        arch.check(self.state_dict(), where="RaptNet")  # the modules above must match the spec

    def forward(
        self, x: torch.Tensor, h0: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x: (B, T, I). Returns mu (B, T, D), log_var (B, T, D), h_T (B, E)."""
        y = x
        h = None
        for layer in self.arch.layers:  # the spec's order; GaussianHead is last
            if isinstance(layer, spec.GRUCell):
                y, h = self.gru(y, None if h0 is None else h0.unsqueeze(0))
                h = h.squeeze(0)
            elif isinstance(layer, spec.GaussianHead):
                mu, raw = y.chunk(2, dim=-1)
                if h is None:  # no recurrent state: the bridge is per step
                    h = torch.zeros(x.shape[0], self.cfg.embed_dim, dtype=x.dtype, device=x.device)
                if not layer.probabilistic:
                    return mu, torch.zeros_like(mu), h
                return mu, soft_clamp(raw, layer.logvar_min, layer.logvar_max), h
            else:
                y = self.get_submodule(layer.name)(y)
                if isinstance(layer, spec.Linear):
                    y = _ACTIVATIONS[layer.activation](y)
        raise AssertionError("the architecture ends with a GaussianHead")


def gaussian_nll(target: torch.Tensor, mu: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """Per-dimension NLL l_{t,i} = 0.5 (log 2pi + log_var + (o - mu)^2 / exp(log_var))."""
    return 0.5 * (LOG_2PI + log_var + (target - mu) ** 2 * torch.exp(-log_var))
