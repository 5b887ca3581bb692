"""Figures of the evidence package: saliency heatmap and kinematics around the detection."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rapt._deps import require
from rapt.explain.saliency import Saliency, SaliencyConfig


def _pyplot():
    mpl = require("matplotlib", extra="report", purpose="explain figures")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def heatmap(sal: Saliency, out: str | os.PathLike, cfg: SaliencyConfig | None = None,
            top: int = 24) -> Path:
    """Dimensions (the ``top`` most attributed, grouped by body part) x seconds before detection;
    red raises the NLL, blue lowers it; the IG onset is the dashed line, per-row onsets dots."""
    plt = _pyplot()
    stats = sal.dimension_stats(cfg)[:top]
    stats.sort(key=lambda r: (r["group"], -r["abs_total"]))
    cols = [sal.names.index(r["name"]) for r in stats]
    a = sal.attributions[:, cols].T
    lim = float(np.abs(a).max()) or 1.0
    t = (sal.steps - sal.detection) * sal.dt
    fig, ax = plt.subplots(figsize=(10, 0.28 * len(cols) + 1.8))
    from matplotlib.colors import SymLogNorm

    # symmetric log: the detection step dominates linearly and would hide the build-up before it
    norm = SymLogNorm(linthresh=lim * 1e-3, vmin=-lim, vmax=lim)
    im = ax.imshow(a, aspect="auto", cmap="RdBu_r", norm=norm, interpolation="nearest",
                   extent=(t[0] - sal.dt / 2, t[-1] + sal.dt / 2, len(cols) - 0.5, -0.5))
    ax.set_yticks(range(len(cols)), [f"{r['name']}  [{r['group']}]" for r in stats], fontsize=7)
    ax.set_xlabel("time before detection (s)")
    onset = sal.onset(cfg)
    ax.axvline((onset - sal.detection) * sal.dt, color="k", ls="--", lw=1, label="IG onset")
    ax.scatter([(r["onset_step"] - sal.detection) * sal.dt for r in stats], range(len(stats)),
               marker="o", s=8, color="k")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"integrated gradients of the detection-step NLL (completeness error "
                 f"{sal.relative_completeness_error:.1%})", fontsize=9)
    fig.colorbar(im, ax=ax, label="attribution (nats, symmetric log)")
    fig.tight_layout()
    return _save(fig, plt, out)


def kinematics(obs: np.ndarray, names: list[str], dims: list[int], detection: int, dt: float,
               out: str | os.PathLike, ig_onset: int | None = None, before: int = 200,
               after: int = 50) -> Path:
    """Raw observations of ``dims`` around the detection (physical units)."""
    plt = _pyplot()
    lo, hi = max(0, detection - before), min(len(obs), detection + after + 1)
    t = (np.arange(lo, hi) - detection) * dt
    n = max(1, len(dims))
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.4 * n + 0.6), sharex=True, squeeze=False)
    for ax, j in zip(axes[:, 0], dims, strict=False):
        ax.plot(t, obs[lo:hi, j], lw=1)
        ax.axvline(0, color="r", lw=1)
        if ig_onset is not None:
            ax.axvline((ig_onset - detection) * dt, color="k", ls="--", lw=1)
        ax.set_ylabel(names[j], fontsize=7, rotation=0, ha="right")
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("time relative to detection (s); red: detection, dashed: IG onset")
    fig.tight_layout()
    return _save(fig, plt, out)


def _save(fig, plt, out) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
