"""The ``per_hour`` operating point: a promised rate of false alarms per hour of nominal operation.

Steps, on the nominal calibration episodes (warm-up steps excluded):

1. **Equalise the dimensions.** Each dimension's NLL tail (and the mean NLL's) is fitted by peaks
   over threshold (:func:`rapt.calibrate.tail.fit_tail`); its threshold is placed at the same
   per-step exceedance probability ``tail_p``. A local risk of 1 then means the same tail
   probability on every dimension, whatever its scale.
2. **CUSUM allowance.** Per channel, ``ref = mean + cusum_drift * std`` of the capped nominal
   risk ``min(local, 1)``: under nominal operation the sums drift down to 0; a persistent excess
   of about ``cusum_drift`` standard deviations accumulates.
3. **Operating point from the block maxima.** Three statistics are streamed over the calibration
   episodes with the k-of-n rule: the single-step model risk (local and global), the range risk of
   the channels without a declared envelope, and the CUSUM. Each is cut into blocks of
   ``block_s`` seconds, the tail of its block maxima is fitted, and its boundary put where the
   predicted rate of blocks that cross it equals its share of ``target_per_hour``
   (``range_share``, ``cusum_share``, the rest for the model gates). This accounts for the number
   of dimensions, their correlation, the control rate and the persistence rule without a union
   bound over dimensions; the union bound is only over the three gates.
4. **Check on held-out nominal episodes.** The alarm events (alarms closer than
   ``event_gap_s`` merged) per hour with an exact Poisson upper bound, and predicted against
   observed block exceedances at several levels (the tail model's own validation).

Channels with a declared envelope keep it (widened by ``declared_margin``) as a hard limit; the
others get bounds from peaks-over-threshold fits to both tails of their values (at ``tail_p``,
never inside the observed range and its margin), scaled by the range gate's own block-maximum fit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from rapt._text import duration
from rapt.calibrate.alarms import count_alarms, count_events, exposure_needed, gap_steps
from rapt.calibrate.gates import (
    Calibration,
    GateConfig,
    Trace,
    _scored_steps,
    conflict_note,
    declared_mask,
    envelope_conflicts,
    range_bounds,
)
from rapt.calibrate.report import CalibrationReport, TailCheck
from rapt.calibrate.tail import TailFit, fit_tail
from rapt.errors import DataError

UPPER_Q = 0.999
"""Upper score quantile recorded for deployment adaptation (:mod:`rapt.calibrate.adapt`)."""
VALIDATION_LEVELS = (100.0, 30.0, 10.0, 3.0, 1.0)
"""Rates per hour at which the tail model's predicted block exceedances are checked."""


def fit_per_hour(
    traces: list[Trace],
    dim_names: list[str],
    cfg: GateConfig,
    holdout: list[Trace] | None = None,
    envelope: tuple[np.ndarray, np.ndarray] | None = None,
    dt: float = 0.02,
    exogenous: np.ndarray | None = None,
    mirror: np.ndarray | None = None,
) -> Calibration:
    """Fit a ``per_hour`` calibration; see the module docstring (``mirror`` as in
    :func:`rapt.calibrate.gates.fit_calibration`)."""
    from rapt._deps import require

    require("scipy", extra="train", purpose="tail-model calibration")
    traces, skipped = _finite_traces(traces)
    if not traces:
        raise DataError("no calibration episode is finite; give nominal episodes without NaN/Inf")
    scores, obs = _scored_steps(traces, cfg.warmup_steps)
    d = scores.shape[1]
    notes: list[str] = []
    # 1. per-dimension and global tails at a common per-step probability
    fits = [fit_tail(scores[:, i], cfg.tail_quantile) for i in range(d)]
    mean = scores.mean(axis=1)
    g_fit = fit_tail(mean, cfg.tail_quantile)
    base = np.median(scores, axis=0)
    thr = np.array([f.quantile(cfg.tail_p) for f in fits])
    g_base = float(np.median(mean))
    g_thr = g_fit.quantile(cfg.tail_p)
    thr = np.maximum(thr, base + 1e-6)
    g_thr = max(g_thr, g_base + 1e-6)
    exo = np.zeros(d, bool) if exogenous is None else np.asarray(exogenous, bool)
    thr = np.where(exo, base + _FAR, thr)  # commands: no local gate (the range gate stays)
    fallbacks = [dim_names[i] for i, f in enumerate(fits) if f.fallback]
    if fallbacks:
        notes.append(
            f"tail fit fell back to the empirical quantile on {len(fallbacks)} dimension(s) "
            f"(e.g. {fallbacks[0]}: {fits[dim_names.index(fallbacks[0])].fallback})"
        )
    declared = declared_mask(envelope, d)
    conflict, conflicts, envelope = envelope_conflicts(obs, envelope, cfg, list(dim_names), mirror)
    lo, hi = range_bounds(obs, cfg.range_margin, cfg.range_min_width, envelope, cfg.declared_margin,
                          conflict)  # fmt: skip
    declared &= ~conflict  # the data set these bounds too: observed ranges from here on
    if conflicts:
        notes.append(conflict_note(conflicts, cfg))
    # channels without a declared envelope: an observed range only where it is supported
    observed = ~declared if cfg.use_range else np.zeros(d, bool)
    support = None
    off = np.zeros(d, bool)
    if observed.any() and cfg.range_undeclared == "off":
        off = observed.copy()
    elif observed.any() and cfg.range_undeclared == "auto":
        support = _range_support(traces, ~observed, cfg, dt)
        off = observed & ~support["ok"]
    observed &= ~off
    if cfg.use_range:
        lo, hi = _tail_range(obs, lo, hi, ~observed, cfg, dt)
        lo, hi = np.where(off, -_FAR, lo), np.where(off, _FAR, hi)
    calib = Calibration(
        config=cfg, dim_names=list(dim_names), local_thr=thr, local_base=base,
        global_thr=float(g_thr), global_base=g_base, range_lo=lo, range_hi=hi,
        risk_scale=1.0, range_scale=1.0,
    )  # fmt: skip
    # 3. operating points from block maxima of the streamed traces: the single-step model gates,
    # the observed-range gate and the CUSUM (after its allowance, step 2) each get a share
    hours = sum(len(t[0]) for t in traces) * dt / 3600.0
    block = max(1, int(round(cfg.block_s / dt)))
    c_share = cfg.cusum_share if cfg.use_cusum else 0.0
    r_share = cfg.range_share if observed.any() else 0.0
    single_rate = cfg.target_per_hour * (1.0 - c_share - r_share)
    single = [r["risk"] for r in _without_range(calib, np.ones(d, bool)).stream(traces)]
    s_scale, s_fit, s_note = _operating_point(single, block, dt, single_rate)
    notes += s_note
    calib.risk_scale = s_scale
    r_scale, r_fit = 1.0, None
    if r_share > 0:
        # the observed-range gate alone: model gates far away, declared channels left out
        probe = replace(_without_range(calib, ~observed), local_thr=base + _FAR,
                        global_thr=g_base + _FAR, risk_scale=1.0)  # fmt: skip
        r_stat = [r["risk"] for r in probe.stream(traces)]
        r_scale, r_fit, r_note = _operating_point(r_stat, block, dt, cfg.target_per_hour * r_share)
        notes += [f"range: {n}" for n in r_note]
        r_scale = max(1.0, r_scale)  # never narrower than the observed range and its margin
    centre, half = 0.5 * (hi + lo), 0.5 * (hi - lo) * np.where(observed, r_scale, 1.0)
    calib.range_lo, calib.range_hi = centre - half, centre + half
    cusum_fit = None
    if cfg.use_cusum:
        # 2. CUSUM allowance from the capped nominal risks (on the final single-step scale)
        local, glob, _ = calib.risks(scores, np.zeros_like(scores))
        capped = np.minimum(np.concatenate([local, glob[:, None]], axis=1), 1.0)
        ref = capped.mean(axis=0) + cfg.cusum_drift * capped.std(axis=0)
        ref[:-1][exo] = _FAR  # commands never accumulate
        calib.cusum_ref, calib.cusum_h = ref, np.ones(d + 1)
        # each channel's sums scaled by a high quantile of its own block maxima (so a channel
        # that drifts in nominal operation does not set the boundary of all the others), then
        # one common factor from the tail of the scaled statistic's block maxima
        sums = [r["cusum_sums"] for r in calib.stream(traces, cusum_sums=True)]
        ch_max = np.concatenate([_block_maxima_2d(c, block) for c in sums])
        unit = np.maximum(np.quantile(ch_max, 0.99, axis=0), cfg.cusum_floor)
        c_stat = [_persist((c / unit).max(axis=1), cfg) for c in sums]
        h, cusum_fit, c_note = _operating_point(c_stat, block, dt, cfg.target_per_hour * c_share)
        if cusum_fit is None or cusum_fit.get("fallback") is not None:
            # a decision interval set from a handful of blocks would alarm on the next drift
            notes.append("CUSUM gate off: too little calibration data to set its decision "
                         f"interval ({len(np.concatenate([_block_maxima(c, block) for c in c_stat]))}"
                         " blocks); give more nominal data to use it")  # fmt: skip
            calib.cusum_ref, calib.cusum_h = None, math.inf
        else:
            notes += [f"CUSUM: {n}" for n in c_note]
            calib.cusum_h = max(h, 1.0) * unit
    fit = {
        "calibration_hours": hours,
        "skipped_non_finite_episodes": skipped,
        "tail_p": cfg.tail_p,
        # the score quantiles deployment adaptation matches (rapt.calibrate.adapt)
        "score_q50": base.tolist(),
        "score_qhi": np.quantile(scores, UPPER_Q, axis=0).tolist(),
        "mean_q50": g_base,
        "mean_qhi": float(np.quantile(mean, UPPER_Q)),
        "tail_fallback_dims": fallbacks,
        "tail_xi": [f.xi for f in fits],
        "global_tail": g_fit.to_dict(),
        "single_step_scale": s_scale,
        "single_step_tail": s_fit,
        "range_scale": r_scale,
        "range_tail": r_fit,
        "cusum_h": np.asarray(calib.cusum_h).tolist() if calib.cusum_ref is not None else None,
        "exogenous": [n for n, e in zip(dim_names, exo) if e],
        "cusum_tail": cusum_fit,
        "range_declared": int(declared.sum()),
        "range_declared_mask": declared.astype(int).tolist(),
        "range_conflicts": conflicts,
        # what the range gate's share of the budget rests on (docs/core.md, "range gate")
        "range_observed": [n for n, o in zip(dim_names, observed) if o],
        "range_observed_off": [n for n, o in zip(dim_names, off) if o],
        "range_observed_per_hour": cfg.target_per_hour * r_share,
        "range_undeclared": cfg.range_undeclared,
        "range_gate": bool(cfg.use_range),
        "range_support": None if support is None else {
            k: v for k, v in support.items() if k != "ok"},
    }
    notes += _range_notes(fit, cfg, list(dim_names))
    calib.report = CalibrationReport(
        mode="per_hour", n_episodes=len(traces), n_steps=int(scores.shape[0]),
        target_per_hour=cfg.target_per_hour,
        hours_needed=exposure_needed(cfg.target_per_hour, cfg.confidence), notes=tuple(notes),
        warning=_too_short(hours, cfg) if hours < 0.02 / cfg.target_per_hour else None, fit=fit,
    )  # fmt: skip
    if holdout:
        holdout, h_skipped = _finite_traces(holdout)
        fit["skipped_non_finite_episodes"] += h_skipped
        calib.report = validate(calib, holdout, dt)
    return calib


def validate(calib: Calibration, traces: list[Trace], dt: float) -> CalibrationReport:
    """``calib``'s report with the alarm events per hour on held-out nominal ``traces`` (and
    their Poisson upper bound), and the tail model's predicted against observed block
    exceedances."""
    cfg = calib.config
    held = count_alarms(calib.stream(traces), dt, cfg.event_gap_s, cfg.confidence)
    checks = None
    fit = calib.report.fit.get("single_step_tail")
    if fit and fit.get("fallback") is None and calib.risk_scale > 0:
        block = max(1, int(round(cfg.block_s / dt)))
        maxima = np.concatenate([_block_maxima(x, block) for x in _single(calib, traces)])
        blocks_per_hour = 3600.0 / (block * dt)
        tf = TailFit(**fit)
        levels = [(level, tf.quantile(level / blocks_per_hour)) for level in VALIDATION_LEVELS]
        checks = tuple(TailCheck(level, x, level * held.hours, int((maxima > x).sum()))
                       for level, x in levels)  # fmt: skip
    return calib.report.with_(held_out=held, tail_check=checks)


_FAR = 1e300
"""A bound no finite value reaches: switches a gate's contribution off without NaNs."""


def _tail_range(obs: np.ndarray, lo: np.ndarray, hi: np.ndarray, declared: np.ndarray,
                cfg: GateConfig, dt: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Observed-range bounds from the tails of each channel's values, both ends.

    An hour of data does not visit the extremes of ten: each end is fitted by peaks over
    threshold with the shape held at 0 or above (no end point estimated from the sample) and put
    at the per-step probability of the range gate's share of the budget, spread over the
    channels. Never inside the observed [min, max] widened by the margin, and never more than the
    observed width beyond the observed extreme: a shape near 1 can put one end a million times
    farther out than the data went, which leaves the range risk (symmetric about the centre of
    the bounds) near 1 on every step; whether the capped bound holds is
    :func:`_range_support`'s question.
    """
    lo, hi = lo.copy(), hi.copy()
    idx = np.flatnonzero(~declared)
    if idx.size == 0:
        return lo, hi
    p = cfg.target_per_hour * cfg.range_share / (3600.0 / dt) / idx.size
    for i in idx:
        x = obs[:, i]
        up = fit_tail(x, cfg.tail_quantile, min_xi=0.0)
        down = fit_tail(-x, cfg.tail_quantile, min_xi=0.0)
        width = max(float(x.max() - x.min()), cfg.range_min_width)
        if up.fallback is None:
            hi[i] = max(hi[i], min(up.quantile(p), float(x.max()) + width))
        if down.fallback is None:
            lo[i] = min(lo[i], max(-down.quantile(p), float(x.min()) - width))
    return lo, hi


SUPPORT_RATIO = 10
"""The observed-range bounds must hold on a deployment this many times longer than the data
they were fitted on (``range_undeclared="auto"``)."""


def _range_support(traces: list[Trace], skip: np.ndarray, cfg: GateConfig,
                   dt: float) -> dict[str, Any]:  # fmt: skip
    """Do observed-range bounds hold on a deployment :data:`SUPPORT_RATIO` times longer than the
    data they were fitted on? Cross-fitted: the calibration is cut into ``SUPPORT_RATIO + 1``
    folds (by episode, or into contiguous pieces of every episode when there are fewer episodes);
    the bounds (:func:`_tail_range`) fitted on each fold are run on the other folds, and a
    channel is supported where its range alarms, over that tenfold exposure, at most at its
    share of the budget (with minutes of data: never). The starts of episodes are in every fold,
    so a channel whose first steps leave the range the rest visits fails here.

    Returns ``ok`` (D,) bool (True on ``skip`` channels), ``events`` per channel, the test
    ``exposure_hours`` and the ``allowed`` events per channel.
    """
    k = SUPPORT_RATIO + 1
    obs = [np.asarray(t[1], np.float64) for t in traces]
    if len(obs) >= k:
        folds = [obs[f::k] for f in range(k)]
    else:
        pieces = [np.array_split(o, k) for o in obs]
        folds = [[p[f] for p in pieces if len(p[f])] for f in range(k)]
    d = obs[0].shape[1]
    gap = gap_steps(cfg.event_gap_s, dt)
    events, steps = np.zeros(d, int), 0
    watched = np.flatnonzero(~skip)
    for f in range(k):
        if not folds[f]:
            continue
        fit = np.concatenate(folds[f])
        lo, hi = range_bounds(fit, cfg.range_margin, cfg.range_min_width)
        lo, hi = _tail_range(fit, lo, hi, skip, cfg, dt)
        for g in range(k):
            if g == f:
                continue
            for o in folds[g]:
                steps += len(o)
                out = (o[:, watched] < lo[watched]) | (o[:, watched] > hi[watched])
                for j in np.flatnonzero(out.any(axis=0)):
                    events[watched[j]] += count_events(out[:, j], gap)
    hours = steps * dt / 3600.0
    allowed = cfg.target_per_hour * cfg.range_share / max(1, watched.size) * hours
    return {"ok": skip | (events <= allowed), "events": events.tolist(), "exposure_hours": hours,
            "allowed": allowed, "ratio": SUPPORT_RATIO}  # fmt: skip


def _range_notes(rep: Mapping[str, Any], cfg: GateConfig, dim_names: list[str]) -> list[str]:
    """What the range gate rests on, in the report's words."""
    if not cfg.use_range:
        return []
    on, off = rep["range_observed"], rep["range_observed_off"]
    notes = []
    if on:
        notes.append(f"range gate: {len(on)} of {len(dim_names)} channels rely on the observed range "
                     f"(e.g. {', '.join(on[:3])}), given {rep['range_observed_per_hour']:g} of the "
                     f"{cfg.target_per_hour:g} false alarms per hour"
                     + ("; not checked at a longer deployment (range_undeclared='on')"
                        if cfg.range_undeclared == "on" else ""))  # fmt: skip
    if off:
        why = "range_undeclared='off'"
        sup = rep.get("range_support")
        if sup is not None:
            ev = sum(e for n, e in zip(dim_names, sup["events"]) if n in set(off))
            why = (f"bounds fitted on 1/{sup['ratio'] + 1} of the calibration crossed {ev} times"
                   f" on the other {sup['ratio']}/{sup['ratio'] + 1} (a deployment "
                   f"{sup['ratio']}x as long; allowed {sup['allowed']:.2g} per channel)")  # fmt: skip
        notes.append(f"range gate off on {len(off)} channel(s) without a declared envelope (e.g. "
                     f"{', '.join(off[:3])}): {why}; declare their limits (--urdf, --roles or "
                     "--schema, a mapping's envelope:) to watch them")  # fmt: skip
    return notes


def _without_range(calib: Calibration, mask: np.ndarray) -> Calibration:
    """A copy whose range gate ignores the channels in ``mask`` and has no CUSUM."""
    lo = np.where(mask, -_FAR, calib.range_lo)
    hi = np.where(mask, _FAR, calib.range_hi)
    return replace(calib, range_lo=lo, range_hi=hi, cusum_ref=None, cusum_h=math.inf)  # no CUSUM


def _single(calib: Calibration, traces: list[Trace]) -> list[np.ndarray]:
    """The single-step model statistic on the scale its tail was fitted on (range gate and CUSUM
    left out, the model gates' scale undone)."""
    probe = _without_range(calib, np.ones(len(calib.dim_names), bool))
    return [r["risk"] * calib.risk_scale for r in probe.stream(traces)]


def _operating_point(
    stats: list[np.ndarray], block: int, dt: float, rate: float
) -> tuple[float, dict[str, Any] | None, list[str]]:
    """The boundary where the tail of the block maxima predicts ``rate`` crossings per hour."""
    maxima = np.concatenate([_block_maxima(s, block) for s in stats]) if stats else np.zeros(0)
    maxima = maxima[np.isfinite(maxima)]
    if maxima.size == 0:
        return 1.0, None, ["no scored blocks: the boundary stays at 1"]
    blocks_per_hour = 3600.0 / (block * dt)
    p = rate / blocks_per_hour
    fit = fit_tail(maxima, q=0.8, min_excess=10)
    notes = []
    if fit.fallback is not None:
        notes.append(f"block-maximum tail fell back to the empirical maximum ({fit.fallback})")
        x = max(1.0, float(maxima.max()) * 1.05)  # never tighter than the per-dimension tails
    else:
        x = fit.quantile(p)
        if not math.isfinite(x):
            notes.append("block-maximum tail is unbounded; using 10 x the largest block maximum")
            x = 10.0 * float(maxima.max())
    return float(max(x, 1e-6)), fit.to_dict(), notes


def _block_maxima(x: np.ndarray, block: int) -> np.ndarray:
    """Maxima of consecutive blocks of ``block`` steps; a short last block is merged into the
    previous one."""
    n = x.shape[0]
    if n == 0:
        return np.zeros(0)
    k = max(1, n // block)
    edges = np.linspace(0, n, k + 1).astype(int)
    return np.maximum.reduceat(np.where(np.isfinite(x), x, -np.inf), edges[:-1])


def _block_maxima_2d(x: np.ndarray, block: int) -> np.ndarray:
    """Per-column block maxima of (T, C): (n_blocks, C)."""
    n = x.shape[0]
    k = max(1, n // block)
    edges = np.linspace(0, n, k + 1).astype(int)
    return np.maximum.reduceat(x, edges[:-1], axis=0)


def _persist(x: np.ndarray, cfg: GateConfig) -> np.ndarray:
    from rapt.calibrate.gates import persistent

    return persistent(x, cfg.persistence_k, cfg.persistence_n)


def _finite_traces(traces: list[Trace]) -> tuple[list[Trace], int]:
    """Drop episodes whose scored steps or observations are not finite (counted, not fatal)."""
    keep = [t for t in traces if np.isfinite(t[0][t[2]]).all() and np.isfinite(t[1]).all()]
    return keep, len(traces) - len(keep)


def _too_short(hours: float, cfg: GateConfig) -> str:
    return (
        f"{duration(hours * 3600)} of nominal calibration data: the boundary for "
        f"{cfg.target_per_hour:g} false alarms per hour is extrapolated far beyond the data; "
        f"showing the rate with {cfg.confidence:.0%} confidence needs about "
        f"{exposure_needed(cfg.target_per_hour, cfg.confidence):.0f} hours of held-out nominal "
        "operation"
    )


__all__ = ["fit_per_hour", "validate"]
