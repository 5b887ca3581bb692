"""Figures of the benchmark report, drawn from a ``rapt-bench/1`` results dict as PNG bytes.

Every function returns ``None`` when the results hold nothing to draw. A detector keeps one
colour in every figure; the model-only variant is dashed (or lighter), the hybrid solid.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from rapt._deps import require
from rapt.bench.results import (
    categories_of,
    category_stats,
    detectors,
    get,
    latency_stats,
    minutes,
    num,
    rate,
    runs,
)

THRESHOLD = 1.0
"""The alarm threshold of a normalised risk trace."""
_VARIANT_STYLE = {"model_only": "--", "hybrid": "-"}
_VARIANT_NAME = {"model_only": "model only", "hybrid": "hybrid"}


def _pyplot():
    mpl = require("matplotlib", extra="report", purpose="benchmark figures")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig, plt) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _array(xs: Any) -> np.ndarray:
    if not isinstance(xs, list | tuple):
        return np.zeros(0)
    return np.array([np.nan if num(x) is None else float(x) for x in xs], dtype=float)


def _colours(dets: list[dict[str, str]]) -> dict[str, Any]:
    plt = _pyplot()
    cmap = plt.get_cmap("tab10")
    names: list[str] = []
    for d in dets:
        if d["detector"] not in names:
            names.append(d["detector"])
    return {n: cmap(i % 10) for i, n in enumerate(names)}


def _by_variant(dets: list[dict[str, str]]) -> list[tuple[str, list[dict[str, str]]]]:
    """Panels: model only, hybrid, then any other variant (an unnamed variant last)."""
    order = ["model_only", "hybrid"] + sorted({d["variant"] for d in dets} - set(_VARIANT_STYLE))
    return [
        (v, [d for d in dets if d["variant"] == v])
        for v in order
        if any(d["variant"] == v for d in dets)
    ]


def roc(results: dict) -> bytes | None:
    """Episode-level ROC curves: one panel per variant, a line per detector; the first seed
    solid, the other seeds faint; the target FPR dotted."""
    dets = detectors(results)
    all_runs = runs(results)
    curves = {}
    for r in all_runs:
        fpr, tpr = _array(get(r, "roc", "fpr")), _array(get(r, "roc", "tpr"))
        if len(fpr) and len(fpr) == len(tpr):
            curves.setdefault(r.get("key"), []).append((r.get("seed"), fpr, tpr))
    dets = [d for d in dets if d["key"] in curves]
    if not dets:
        return None
    plt = _pyplot()
    colours = _colours(dets)
    panels = _by_variant(dets)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6), squeeze=False)
    target = num(get(results, "protocol_a", "setup", "fpr"))
    for ax, (variant, group) in zip(axes[0], panels):
        for d in group:
            cs = sorted(curves[d["key"]], key=lambda c: (num(c[0]) is None, num(c[0]) or 0))
            auroc = [num(get(r, "episode_auroc")) for r in all_runs if r.get("key") == d["key"]]
            auroc = [a for a in auroc if a is not None]
            name = d["label"] + (f" ({np.mean(auroc):.3f})" if auroc else "")
            for i, (_, fpr, tpr) in enumerate(cs):
                ax.plot(
                    fpr,
                    tpr,
                    color=colours[d["detector"]],
                    lw=1.6 if i == 0 else 0.8,
                    alpha=1.0 if i == 0 else 0.3,
                    label=name if i == 0 else None,
                )
        ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls=":")
        if target is not None:
            ax.axvline(target, color="0.3", lw=0.8, ls="--", label=f"FPR {target:.1%}")
        ax.set_xlim(-0.01, 1.01)
        ax.set_ylim(-0.01, 1.01)
        ax.set_xlabel("episode FPR")
        ax.set_ylabel("episode TPR")
        ax.set_title(_VARIANT_NAME.get(variant, variant or "detectors"), fontsize=10)
        ax.legend(loc="lower right", fontsize=7, title="episode AUROC, mean", title_fontsize=7)
    fig.tight_layout()
    return _png(fig, plt)


def categories(results: dict) -> bytes | None:
    """Per-category TPR at the calibrated threshold: grouped bars (one panel per variant)."""
    dets = detectors(results)
    stats = {d["key"]: category_stats(results, d["key"]) for d in dets}
    dets = [d for d in dets if any(m is not None for m, _ in stats[d["key"]].values())]
    cats = [c for c in categories_of(results) if any(c in stats[d["key"]] for d in dets)]
    if not dets or not cats:
        return None
    plt = _pyplot()
    colours = _colours(dets)
    panels = _by_variant(dets)
    fig, axes = plt.subplots(
        len(panels), 1, figsize=(max(8.0, 0.75 * len(cats) + 3), 3.3 * len(panels)), squeeze=False
    )
    x = np.arange(len(cats))
    for ax, (variant, group) in zip(axes[:, 0], panels):
        w = 0.8 / len(group)
        for i, d in enumerate(group):
            ms = [stats[d["key"]].get(c, (None, None)) for c in cats]
            mean = np.array([np.nan if m is None else m for m, _ in ms])
            std = np.array([0.0 if s is None else s for _, s in ms])
            ax.bar(
                x - 0.4 + w * (i + 0.5),
                np.nan_to_num(mean),
                w,
                yerr=std,
                color=colours[d["detector"]],
                error_kw={"lw": 0.6, "capsize": 1.5},
                label=d["label"],
            )
        ax.set_xticks(x, cats, rotation=35, ha="right", fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("TPR")
        ax.set_title(_VARIANT_NAME.get(variant, variant or "detectors"), fontsize=10)
        ax.legend(fontsize=7, ncol=min(3, len(group)), loc="upper left", bbox_to_anchor=(1.0, 1.0))
        ax.grid(axis="y", lw=0.3)
    fig.tight_layout()
    return _png(fig, plt)


def traces(results: dict) -> bytes | None:
    """Risk traces of the example episodes: a panel per example, a line per detector; the fault
    onset (red dashed), the fall (black dotted, triangle) and the alarm threshold 1.0 (grey)."""
    exs = get(results, "protocol_a", "examples")
    exs = (
        [e for e in exs if isinstance(get(e, "risk"), dict) and e["risk"]]
        if isinstance(exs, list)
        else []
    )
    if not exs:
        return None
    plt = _pyplot()
    dets = {d["key"]: d for d in detectors(results)}
    colours = _colours(list(dets.values()))
    fig, axes = plt.subplots(len(exs), 1, figsize=(11, 2.9 * len(exs)), squeeze=False)
    for ax, ex in zip(axes[:, 0], exs):
        dt = num(ex.get("dt")) or 0.02
        peak = 0.0
        for key, risk in ex["risk"].items():
            y = _array(risk)
            if not len(y):
                continue
            d = dets.get(key, {"detector": key, "variant": "", "label": key})
            ax.plot(
                np.arange(len(y)) * dt,
                y,
                lw=0.9,
                color=colours.get(d["detector"], "0.4"),
                ls=_VARIANT_STYLE.get(d["variant"], "-"),
                label=d["label"],
            )
            if np.isfinite(y).any():
                peak = max(peak, float(np.nanmax(y)))
        ax.axhline(THRESHOLD, color="0.45", lw=1.0, label="alarm threshold")
        onset, fall = num(ex.get("onset_step")), num(ex.get("fall_step"))
        if onset is not None:
            ax.axvline(onset * dt, color="tab:red", ls="--", lw=1.2, label="fault onset")
        if fall is not None:
            ax.axvline(fall * dt, color="k", ls=":", lw=1.2)
            ax.plot(
                [fall * dt],
                [0.96],
                marker="v",
                color="k",
                ms=8,
                ls="none",
                transform=ax.get_xaxis_transform(),
                label="fall",
            )
        if peak > 30:
            ax.set_yscale("symlog", linthresh=THRESHOLD)
        when = f", onset {onset * dt:.2f} s" if onset is not None else ""
        when += f", fell at {fall * dt:.2f} s" if fall is not None else ", did not fall"
        ax.set_title(
            f"seed {ex.get('seed', '–')}, episode {ex.get('episode', '–')}: "
            f"{ex.get('fault', '–')}{when}",
            fontsize=9,
        )
        ax.set_ylabel("risk")
        ax.legend(fontsize=6.5, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return _png(fig, plt)


def latency(results: dict) -> bytes | None:
    """Per-step latency: median (mean ± std over seeds) as bars, p99 as a black tick; log scale
    when the detectors span more than a factor of 20."""
    dets = detectors(results)
    stats = {d["key"]: latency_stats(results, d["key"]) for d in dets}
    dets = [d for d in dets if stats[d["key"]][0] is not None]
    if not dets:
        return None
    plt = _pyplot()
    colours = _colours(dets)
    fig, ax = plt.subplots(figsize=(8, 0.34 * len(dets) + 1.3))
    y = np.arange(len(dets))[::-1]
    for yi, d in zip(y, dets):
        mean, std, p99 = stats[d["key"]]
        ax.barh(
            yi,
            mean,
            xerr=std or 0.0,
            color=colours[d["detector"]],
            height=0.7,
            alpha=0.55 if d["variant"] == "model_only" else 1.0,
            error_kw={"lw": 0.7},
        )
        if p99 is not None:
            ax.plot([p99], [yi], marker="|", color="k", ms=12, mew=1.5, ls="none")
    ax.set_yticks(y, [d["label"] for d in dets], fontsize=8)
    vals = [v for k in stats for v in stats[k][::2] if v is not None and v > 0]
    if vals and max(vals) / min(vals) > 20:
        ax.set_xscale("log")
    ax.set_xlabel("per-step latency (ms): bar median (± std over seeds), tick p99")
    ax.grid(axis="x", lw=0.3, which="both")
    fig.tight_layout()
    return _png(fig, plt)


def protocol_b(results: dict) -> bytes | None:
    """Protocol B: episode FPR against the nominal run's duration, deployment-calibrated
    thresholds (solid, circles) against the simulation's (dashed, squares); a panel per variant."""
    rows = get(results, "protocol_b", "rows")
    pts: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for r in rows if isinstance(rows, list) else []:
        mins = minutes(get(r, "subset"))
        fpr = num(get(r, "fpr"))
        fpr = rate(get(r, "fp"), get(r, "tn")) if fpr is None else fpr
        if mins is not None and fpr is not None and isinstance(r.get("key"), str):
            pts.setdefault((r["key"], str(r.get("calibration"))), []).append((mins, fpr))
    dets = [d for d in detectors(results) if any(k == d["key"] for k, _ in pts)]
    if not dets:
        return None
    plt = _pyplot()
    colours = _colours(dets)
    panels = _by_variant(dets)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.4 * len(panels), 4.0), squeeze=False)
    ticks = sorted({m for v in pts.values() for m, _ in v})
    style = {"deployment": ("-", "o"), "sim": ("--", "s")}
    for ax, (variant, group) in zip(axes[0], panels):
        for d in group:
            for cal in ["deployment", "sim"] + sorted(
                {c for k, c in pts if k == d["key"]} - set(style)
            ):
                p = sorted(pts.get((d["key"], cal), []))
                if not p:
                    continue
                ls, mk = style.get(cal, (":", "^"))
                ax.plot(
                    [m for m, _ in p],
                    [f for _, f in p],
                    ls=ls,
                    marker=mk,
                    ms=5,
                    lw=1.2,
                    color=colours[d["detector"]],
                    label=f"{d['label']}, {cal}",
                )
        ax.set_xscale("log")
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("nominal run duration (min)")
        ax.set_ylabel("episode FPR")
        ax.set_title(_VARIANT_NAME.get(variant, variant or "detectors"), fontsize=10)
        ax.legend(fontsize=6.5, loc="upper left")
        ax.grid(lw=0.3)
    fig.tight_layout()
    return _png(fig, plt)
