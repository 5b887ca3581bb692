"""The baselines' torch networks (Deep SVDD, LSTM-VAE, PatchAD), defined once at module level.

Imports torch at the top: the detector modules import it lazily from inside ``fit``, so importing
:mod:`rapt.baselines` stays torch-free. The models themselves are described in the detector
modules' docstrings (:mod:`rapt.baselines.deepsvdd`, :mod:`~rapt.baselines.lstm_vae`,
:mod:`~rapt.baselines.patchad`).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from rapt.model.network import soft_clamp

# ---------------------------------------------------------------------------------- Deep SVDD


def deepsvdd_mlp(in_dim: int, hidden: tuple[int, ...], rep_dim: int, negative_slope: float) -> nn.Sequential:
    """Bias-free MLP phi with LeakyReLU (no bias, no bounded activation: no hypersphere collapse)."""
    layers: list[nn.Module] = []
    prev = in_dim
    for h in hidden:
        layers += [nn.Linear(prev, h, bias=False), nn.LeakyReLU(negative_slope)]
        prev = h
    layers.append(nn.Linear(prev, rep_dim, bias=False))
    return nn.Sequential(*layers)


# ---------------------------------------------------------------------------------- LSTM-VAE


class LSTMVAE(nn.Module):
    """x (B, T, D) -> LSTM -> (mu_z, log var_z) per step; z -> tanh MLP -> (mu_x, log var_x)."""

    def __init__(self, obs_dim: int, hidden: int, latent: int, decoder_hidden: int,
                 logvar_min: float, logvar_max: float) -> None:  # fmt: skip
        super().__init__()
        self.lstm = nn.LSTM(obs_dim, hidden, batch_first=True)
        self.to_z = nn.Linear(hidden, 2 * latent)
        self.dec1 = nn.Linear(latent, decoder_hidden)
        self.dec2 = nn.Linear(decoder_hidden, 2 * obs_dim)
        self.logvar_min, self.logvar_max = logvar_min, logvar_max

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, raw = self.dec2(torch.tanh(self.dec1(z))).chunk(2, dim=-1)
        return mu, soft_clamp(raw, self.logvar_min, self.logvar_max)

    def forward(self, x: torch.Tensor, sample: bool):
        h, _ = self.lstm(x)
        mu_z, lv_z = self.to_z(h).chunk(2, dim=-1)
        z = mu_z + torch.randn_like(mu_z) * torch.exp(0.5 * lv_z) if sample else mu_z
        mu_x, lv_x = self.decode(z)
        return mu_x, lv_x, mu_z, lv_z


# ---------------------------------------------------------------------------------- PatchAD


def _mlp(width: int, hidden: int) -> nn.Module:
    return nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))


class TokenMixer(nn.Module):
    """Per-scale MLPs over the tokens of every scale at once: one masked (block-diagonal) weight
    per layer, so tokens of different scales never mix."""

    def __init__(self, counts: list[int], expansion: int) -> None:
        super().__init__()
        hidden = [expansion * n for n in counts]
        n_in, n_hid = sum(counts), sum(hidden)
        mask = torch.zeros(n_hid, n_in)
        a = b = 0
        for n, h in zip(counts, hidden):
            mask[b : b + h, a : a + n] = 1.0
            a, b = a + n, b + h
        self.register_buffer("mask", mask)
        self.fc1, self.fc2 = nn.Linear(n_in, n_hid), nn.Linear(n_hid, n_in)
        with torch.no_grad():  # each block initialised as its own Linear(n, h) would be
            a = b = 0
            for n, h in zip(counts, hidden):
                self.fc1.weight[b : b + h, a : a + n].uniform_(-(n**-0.5), n**-0.5)
                self.fc2.weight[a : a + n, b : b + h].uniform_(-(h**-0.5), h**-0.5)
                a, b = a + n, b + h

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.gelu(F.linear(x, self.fc1.weight * self.mask, self.fc1.bias))
        return F.linear(h, self.fc2.weight * self.mask.T, self.fc2.bias)


class MixerBlock(nn.Module):
    """x (B, C, L, d): mix tokens (within each scale), then channels, then features."""

    def __init__(self, counts: list[int], d_model: int, n_channels: int, channel_hidden: int,
                 expansion: int) -> None:  # fmt: skip
        super().__init__()
        d = d_model
        self.norm_tok, self.tok = nn.LayerNorm(d), TokenMixer(counts, expansion)
        self.norm_ch, self.ch = nn.LayerNorm(d), _mlp(n_channels, channel_hidden)
        self.norm_feat, self.feat = nn.LayerNorm(d), _mlp(d, expansion * d)

    def forward(self, x: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.tok(self.norm_tok(x).transpose(-1, -2).contiguous()).transpose(-1, -2)
        if keep is not None:  # channel and feature mixers act per token: keep only these
            x = x[:, :, keep, :]
        x = x + self.ch(self.norm_ch(x).permute(0, 2, 3, 1).contiguous()).permute(0, 3, 1, 2)
        return x + self.feat(self.norm_feat(x))


class PatchEncoder(nn.Module):
    """One view (inter or intra) over all scales: per-scale embeddings, Mixer blocks, head."""

    def __init__(self, inter: bool, window: int, patch_sizes: tuple[int, ...], d_model: int,
                 n_channels: int, channel_hidden: int, expansion: int, n_layers: int) -> None:  # fmt: skip
        super().__init__()
        w, d, sizes = window, d_model, patch_sizes
        self.inter, self.window, self.sizes, self.d_model = inter, w, tuple(sizes), d
        # inter: tokens = patches (n = w / p of them), values = the p steps of a patch;
        # intra: tokens = in-patch positions (p), values = that position in each patch (n)
        counts = [w // p if inter else p for p in sizes]
        values = [p if inter else w // p for p in sizes]
        self.embed = nn.ModuleList([nn.Linear(v, d) for v in values])
        self.pos = nn.Parameter(torch.randn(sum(counts), d) * 0.02)
        self.blocks = nn.ModuleList([MixerBlock(counts, d, n_channels, channel_hidden, expansion)
                                     for _ in range(n_layers)])  # fmt: skip
        self.proj = nn.Linear(d, d)
        self.counts = counts
        # the token holding the window's last step, per scale: last patch / last position
        self.register_buffer("last", torch.tensor(np.cumsum(counts) - 1, dtype=torch.long))
        # row order of the intra block-diagonal embedding: time tau = j + k p <- row j n + k
        perms = []
        for p in sizes:
            tau = np.arange(w)
            perms.append((tau % p) * (w // p) + tau // p)
        self._perms = [torch.as_tensor(q, dtype=torch.long) for q in perms]
        self._cached: tuple[torch.Tensor, torch.Tensor] | None = None

    def train(self, mode: bool = True):
        self._cached = None
        return super().train(mode)

    def embedding(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All per-scale patch embeddings as one (W, tokens * d) matrix and its bias.

        Token k of the inter view at scale p applies that scale's Linear(p, d) to steps
        k p .. k p + p - 1; token j of the intra view applies Linear(n, d) to the steps
        j, j + p, j + 2p, ... The same weights are shared by every patch (position).
        """
        if self._cached is not None:
            return self._cached
        mats, biases = [], []
        for n, emb, perm in zip(self.counts, self.embed, self._perms):
            block = torch.block_diag(*([emb.weight.T] * n))  # (W, n * d)
            mats.append(block if self.inter else block[perm])
            biases.append(emb.bias.repeat(n))
        out = torch.cat(mats, dim=1), torch.cat(biases) + self.pos.reshape(-1)
        if not self.training:
            self._cached = (out[0].detach(), out[1].detach())
        return out

    def forward(self, x: torch.Tensor, last_only: bool = False) -> torch.Tensor:
        """x (B, C, W) -> normalised logits (B, C, tokens, d); (B, C, n_scales, d) when
        ``last_only``, for the tokens of the last time step."""
        b, c, _ = x.shape
        w, d = self.window, self.d_model
        if self.training:  # per-scale Linear layers (cheaper to differentiate)
            parts = []
            for p, emb in zip(self.sizes, self.embed):
                patches = x.reshape(b, c, w // p, p)
                parts.append(emb(patches if self.inter else patches.transpose(-1, -2)))
            h = torch.cat(parts, dim=2) + self.pos
        else:  # the same map as one cached matrix
            mat, bias = self.embedding()
            h = torch.addmm(bias, x.reshape(b * c, w), mat).view(b, c, -1, d)
        for i, blk in enumerate(self.blocks):
            h = blk(h, self.last if last_only and i == len(self.blocks) - 1 else None)
        return F.layer_norm(h, (d,))

    def split(self, h: torch.Tensor) -> list[torch.Tensor]:
        return list(torch.split(h, self.counts, dim=2))


def _skl_sg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean over time of KL(A || sg B) + KL(sg B || A), gradient into A only.

    a, b: log-probabilities (B, C, tokens_a, d) and (B, C, tokens_b, d)."""
    b = b.detach()
    pa, pb = a.exp(), b.exp()
    kl_ab = (pa * a).sum(-1).mean(-1) - (pa.mean(2) * b.mean(2)).sum(-1)
    kl_ba = (pb * b).sum(-1).mean(-1) - (pb.mean(2) * a.mean(2)).sum(-1)
    return (kl_ab + kl_ba).mean()


class PatchAD(nn.Module):
    """The two views (inter- and intra-patch) and the optional channel mix (D > channels).

    ``cfg``: a :class:`rapt.baselines.patchad.PatchADConfig`."""

    def __init__(self, obs_dim: int, cfg) -> None:
        super().__init__()
        n_channels = min(obs_dim, cfg.channels)
        view = dict(window=cfg.window, patch_sizes=cfg.patch_sizes, d_model=cfg.d_model,
                    n_channels=n_channels, channel_hidden=cfg.channel_hidden,
                    expansion=cfg.expansion, n_layers=cfg.n_layers)  # fmt: skip
        self.inter, self.intra = PatchEncoder(inter=True, **view), PatchEncoder(inter=False, **view)
        self.mix_in = nn.Linear(obs_dim, n_channels, bias=False) if obs_dim > n_channels else None
        self.instance_norm, self.push = cfg.instance_norm, cfg.push
        self.proj_weight, self.n_scales = cfg.proj_weight, len(cfg.patch_sizes)

    def prepare(self, x: torch.Tensor) -> torch.Tensor:
        """(B, W, D) window -> (B, C, W), instance-normalised when configured."""
        if self.mix_in is not None:
            x = self.mix_in(x)
        x = x.transpose(1, 2)
        if self.instance_norm:
            x = (x - x.mean(-1, keepdim=True)) / (x.std(-1, keepdim=True) + 1e-5)
        return x

    def score(self, x: torch.Tensor) -> torch.Tensor:
        """(B, W, D) windows -> (B,) discrepancy at the last time step."""
        x = self.prepare(x)
        lp = F.log_softmax(self.inter(x, last_only=True), -1)
        ln = F.log_softmax(self.intra(x, last_only=True), -1)
        skl = ((lp.exp() - ln.exp()) * (lp - ln)).sum(-1)  # KL(P||N) + KL(N||P): (B, C, scales)
        return skl.sum(-1).mean(-1)

    def loss(self, x: torch.Tensor) -> torch.Tensor:
        """The training objective, averaged over scales and over every (batch, channel, time)
        position of the windows.

        Time tau of a window pairs inter token tau // p with intra token tau % p, and over the
        window every (patch, position) pair occurs exactly once, so the mean over time of
        KL(A_tau || B_tau) = mean_a sum A log A - sum_f mean_a(A_f) mean_b(log B_f): computed
        from per-token quantities, without expanding to time steps.
        """
        x = self.prepare(x)
        h_inter, h_intra = self.inter(x), self.intra(x)
        cont = proj = x.new_zeros(())
        for hp, hn in zip(self.inter.split(h_inter), self.intra.split(h_intra)):
            lp, ln = F.log_softmax(hp, -1), F.log_softmax(hn, -1)
            lpp = F.log_softmax(self.inter.proj(hp), -1)
            lnp = F.log_softmax(self.intra.proj(hn), -1)
            cont = cont + _skl_sg(ln, lp) + (-1.0 if self.push else 1.0) * _skl_sg(lp, ln)
            proj = proj + _skl_sg(lpp, ln) + _skl_sg(lnp, lp)
        return ((1 - self.proj_weight) * cont + self.proj_weight * proj) / self.n_scales
