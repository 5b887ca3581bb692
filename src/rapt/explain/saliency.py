"""Temporal saliency: integrated gradients of the detection-step NLL over the history window.

After a detection at step ``t`` the objective is the summed per-dimension NLL of the observation
at ``t``, seen as a function of the normalised window that produced it. The recurrent state that
entered the window is computed from the earlier part of the episode and held fixed.

Window layout, ``H = window`` (both objectives; ``F = D`` or ``D + A``)::

    row      0 ..... H-1   H
    obs      z_{t-H} ..... z_t          z = (o - mean) / std, the target at row H
    actions  a_{t-H} ..... a_{t-1} (0)  forward dynamics only; row H feeds nothing

* reconstruction: the network reads rows 0..H and its output at row H describes z_t.
* forward dynamics: the network reads [z, a] at rows 0..H-1 and its output at row H-1 predicts
  z_t (row H), so the target observation is attributed too.

The baseline is the nominal mean (zeros in normalised space). Completeness: the attributions sum
to objective(input) - objective(baseline) up to the quadrature error reported as
``completeness_error``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from rapt._deps import require
from rapt.channels import ChannelSchema
from rapt.checkpoint import Checkpoint
from rapt.errors import ConfigError, DataError
from rapt.explain.groups import channel_groups


@dataclass(frozen=True)
class SaliencyConfig:
    """How the saliency map is computed and summarised."""

    window: int = 200
    """History length H in steps before the detection step."""
    n_steps: int = 50
    """Integration steps along the straight path from the baseline to the input."""
    onset_fraction: float = 0.2
    """A dimension's onset is the first step whose smoothed |attribution| exceeds this fraction
    of its peak."""
    smooth: int = 5
    """Moving-average width (steps) applied to |attribution| before onset and peak."""
    backend: Literal["auto", "captum", "builtin"] = "auto"
    """``captum`` (IntegratedGradients, Gauss-Legendre), ``builtin`` (midpoint rule), ``auto``:
    captum when installed."""

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ConfigError(f"window={self.window}; must be >= 1 step, e.g. 200")
        if self.n_steps < 2:
            raise ConfigError(f"n_steps={self.n_steps}; must be >= 2, e.g. 50")
        if not 0.0 < self.onset_fraction < 1.0:
            raise ConfigError(f"onset_fraction={self.onset_fraction}; must be in (0, 1), e.g. 0.2")
        if self.smooth < 1:
            raise ConfigError(f"smooth={self.smooth}; must be >= 1 step")
        if self.backend not in ("auto", "captum", "builtin"):
            raise ConfigError(f"backend={self.backend!r}; choose auto, captum or builtin")


@dataclass
class Saliency:
    """Attribution of one detection. Steps are episode indices; times are seconds."""

    attributions: np.ndarray
    """(H+1, F) float64: rows are steps ``start .. detection``, columns ``names``."""
    names: list[str]
    """Observation dimension names, then (forward dynamics) the action names."""
    groups: list[str]
    """Attribution group of each column, from the channel schema
    (:data:`rapt.explain.groups.GROUPS`: legs, arms, torso, imu, command, actions, unknown, ...)."""
    start: int
    detection: int
    dt: float
    objective_input: float
    objective_baseline: float
    completeness_error: float
    """|sum(attributions) - (objective_input - objective_baseline)|."""
    backend: str

    @property
    def steps(self) -> np.ndarray:
        return np.arange(self.start, self.detection + 1)

    @property
    def relative_completeness_error(self) -> float:
        gap = abs(self.objective_input - self.objective_baseline)
        return self.completeness_error / max(gap, 1e-12)

    def dimension_stats(self, cfg: SaliencyConfig | None = None) -> list[dict]:
        """Per column: total (signed) and absolute attribution, peak, peak step and onset step,
        sorted by absolute total, largest first."""
        cfg = cfg or SaliencyConfig()
        mag = _smooth(np.abs(self.attributions), cfg.smooth)
        out = []
        for j, name in enumerate(self.names):
            col = mag[:, j]
            peak = float(col.max())
            k_peak = int(col.argmax())
            above = np.nonzero(col >= cfg.onset_fraction * peak)[0] if peak > 0 else []
            k_on = int(above[0]) if len(above) else k_peak
            out.append({
                "name": name,
                "group": self.groups[j],
                "total": float(self.attributions[:, j].sum()),
                "abs_total": float(np.abs(self.attributions[:, j]).sum()),
                "peak": peak,
                "peak_step": self.start + k_peak,
                "onset_step": self.start + k_on,
                "onset_before_detection_s": (self.detection - self.start - k_on) * self.dt,
            })
        return sorted(out, key=lambda r: -r["abs_total"])

    def group_shares(self) -> dict[str, float]:
        """Share of the absolute attribution per attribution group (sums to 1)."""
        mag = np.abs(self.attributions).sum(axis=0)
        total = max(float(mag.sum()), 1e-300)
        shares: dict[str, float] = {}
        for g, m in zip(self.groups, mag, strict=True):
            shares[g] = shares.get(g, 0.0) + float(m) / total
        return dict(sorted(shares.items(), key=lambda kv: -kv[1]))

    def onset(self, cfg: SaliencyConfig | None = None, top: int = 3) -> int:
        """Episode-level onset: the earliest onset among the ``top`` most attributed columns."""
        stats = self.dimension_stats(cfg)[:top]
        return min(r["onset_step"] for r in stats)

    def summary(self, cfg: SaliencyConfig | None = None, top: int = 10) -> dict:
        """JSON-ready summary: completeness, onset, group shares, top dimensions."""
        cfg = cfg or SaliencyConfig()
        onset = self.onset(cfg)
        return {
            "window_start_step": self.start,
            "detection_step": self.detection,
            "backend": self.backend,
            "objective_input": self.objective_input,
            "objective_baseline": self.objective_baseline,
            "completeness_error": self.completeness_error,
            "relative_completeness_error": self.relative_completeness_error,
            "onset_step": onset,
            "onset_before_detection_s": (self.detection - onset) * self.dt,
            "group_shares": self.group_shares(),
            "top_dimensions": self.dimension_stats(cfg)[:top],
            "config": asdict(cfg),
        }


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    kernel = np.ones(width) / width
    return np.stack([np.convolve(x[:, j], kernel, mode="same") for j in range(x.shape[1])], 1)


def load_torch_model(ckpt: Checkpoint):
    """The checkpoint's network as a float64 torch module in eval mode (a channel-mask model as
    its scoring view: nothing is missing in the episode explained)."""
    torch = require("torch", extra="train", purpose="saliency (rapt explain)")
    from rapt.model.network import RaptNet

    ckpt = ckpt.scoring_view()
    net = RaptNet(ckpt.model)
    state = {k: torch.from_numpy(np.asarray(v)) for k, v in ckpt.weights.items()}
    net.load_state_dict(state)
    return net.double().eval()


def integrated_gradients(
    ckpt: Checkpoint,
    obs: np.ndarray,
    actions: np.ndarray | None,
    detection: int,
    cfg: SaliencyConfig | None = None,
    dt: float | None = None,
    channels: ChannelSchema | None = None,
) -> Saliency:
    """Attribute the NLL at ``detection`` to the normalised window before it.

    Args:
        ckpt: the monitor checkpoint (either objective).
        obs: (T, D) physical units, the episode's observations.
        actions: (T, A) or None; required for forward dynamics.
        detection: episode step of the detection (>= 1 for forward dynamics).
        cfg: window, integration steps, backend.
        dt: seconds per step (default the checkpoint's).
        channels: what each observation channel is (its role and body part give its group);
            default the checkpoint's schema, where an undeclared channel is ``unknown``.
    """
    torch = require("torch", extra="train", purpose="saliency (rapt explain)")
    from rapt.model.network import gaussian_nll

    cfg = cfg or SaliencyConfig()
    schema = channels if channels is not None else ckpt.channel_schema()
    schema.check_names(ckpt.dim_names, where="checkpoint")
    dynamics = ckpt.model.objective == "forward_dynamics"
    T = obs.shape[0]
    if not (1 if dynamics else 0) <= detection < T:
        raise DataError(f"detection step {detection} outside the episode (0..{T - 1}); "
                        "pass a step at which the monitor alarmed")
    if dynamics and actions is None:
        raise DataError("forward-dynamics saliency needs the episode's actions; none recorded")
    z = (obs - ckpt.obs_norm.mean) / ckpt.obs_norm.std
    cols = [z]
    names = list(ckpt.dim_names)
    if dynamics:
        za = (actions - ckpt.act_norm.mean) / ckpt.act_norm.std
        cols.append(za)
        names += list(ckpt.action_names or [f"action_{k}" for k in range(za.shape[1])])
    x_all = np.concatenate(cols, axis=1).astype(np.float64)
    start = max(0, detection - cfg.window)
    window = x_all[start : detection + 1].copy()
    d = z.shape[1]
    if dynamics:
        window[-1, d:] = 0.0  # the action at the detection step feeds nothing

    net = load_torch_model(ckpt)
    with torch.no_grad():
        h0 = None
        if start > 0:
            _, _, h0 = net(torch.from_numpy(x_all[None, :start]))

    def objective(w: torch.Tensor) -> torch.Tensor:
        """w: (B, H+1, F) -> summed NLL of row H, (B,)."""
        h = None if h0 is None else h0.expand(w.shape[0], -1).contiguous()
        if dynamics:
            mu, lv, _ = net(w[:, :-1], h)
            return gaussian_nll(w[:, -1, :d], mu[:, -1], lv[:, -1]).sum(-1)
        mu, lv, _ = net(w, h)
        return gaussian_nll(w[:, -1], mu[:, -1], lv[:, -1]).sum(-1)

    x = torch.from_numpy(window[None])
    base = torch.zeros_like(x)
    backend = _pick_backend(cfg.backend)
    if backend == "captum":
        from captum.attr import IntegratedGradients

        attr = IntegratedGradients(objective).attribute(x, baselines=base, n_steps=cfg.n_steps)
        attr = attr.detach()
    else:
        attr = _midpoint_ig(objective, x, base, cfg.n_steps)
    attr_np = attr[0].numpy().astype(np.float64)
    with torch.no_grad():
        f_in, f_base = float(objective(x)[0]), float(objective(base)[0])
    groups = channel_groups(schema, extra=len(names) - d)
    return Saliency(
        attributions=attr_np,
        names=names,
        groups=groups,
        start=start,
        detection=detection,
        dt=float(dt if dt is not None else ckpt.dt),
        objective_input=f_in,
        objective_baseline=f_base,
        completeness_error=abs(float(attr_np.sum()) - (f_in - f_base)),
        backend=backend,
    )


def _pick_backend(choice: str) -> str:
    if choice == "builtin":
        return "builtin"
    try:
        import captum.attr  # noqa: F401
    except ImportError:
        if choice == "captum":
            require("captum", extra="train", purpose="captum integrated gradients")
        return "builtin"
    return "captum"


def _midpoint_ig(objective, x, base, n_steps: int):
    """Integrated gradients by the midpoint rule, all path points in one batch."""
    import torch

    alphas = (torch.arange(n_steps, dtype=x.dtype) + 0.5) / n_steps
    path = (base + alphas.view(-1, 1, 1) * (x - base)).requires_grad_(True)
    (grad,) = torch.autograd.grad(objective(path).sum(), path)
    return (x - base) * grad.mean(0, keepdim=True)
