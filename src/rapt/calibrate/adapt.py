"""Deployment adaptation: refit the score scale per dimension on minutes of nominal data.

A simulation-calibrated monitor meets a robot whose sensors are noisier, or a controller one step
slower, and every NLL is shifted and stretched a little. Refitting the whole tail model on ten
minutes of deployment data would extrapolate a per-hour operating point from 30,000 steps.
Instead, per dimension (and for the mean NLL), an affine map of the score is fitted so that the
deployment median and upper quantile land on the simulation's::

    s' = (s - a) / c,     c = max(1, (q_hi_dep - q_50_dep) / (q_hi_sim - q_50_sim)),
                          a = max(q_hi_dep - c * q_hi_sim, q_50_dep - c * q_50_sim, 0 if c == 1)

so the well-measured simulation tails (and their per-hour operating point) apply to the adapted
scores. Inflation only (``c >= 1``, and with ``c == 1`` a non-negative offset): adaptation never
makes a dimension more sensitive than the validated simulation calibration. The map folds into
the gate parameters (base ``a + c * base``, span ``c * span``), so no runtime changes. Observed
range bounds are widened to the union with the deployment range (with a margin of 30 % of its
width on each side, since minutes of data visit less of the range); declared limits stay.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rapt.calibrate.gates import Calibration, Trace, _scored_steps, range_bounds
from rapt.calibrate.per_hour import UPPER_Q
from rapt.errors import NotFittedError

ADAPT_RANGE_MARGIN = 0.3
"""Margin (fraction of the width, each side) on the observed deployment range that adaptation adds
to the observed-range bounds."""


def _affine(dep: np.ndarray, sim_q: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    d50, dhi = np.quantile(dep, 0.5, axis=0), np.quantile(dep, UPPER_Q, axis=0)
    s50, shi = sim_q
    c = np.maximum(1.0, (dhi - d50) / np.maximum(shi - s50, 1e-9))
    a = np.maximum(dhi - c * shi, d50 - c * s50)
    a = np.where(c == 1.0, np.maximum(a, 0.0), a)
    return a, c


def adapt_calibration(calib: Calibration, traces: list[Trace], dt: float = 0.02) -> Calibration:
    """The simulation ``calib`` adapted to deployment nominal ``traces`` (scored by the same model)."""
    rep = calib.report.fit
    if "score_q50" not in rep or "score_qhi" not in rep:
        raise NotFittedError(
            "this calibration has no score quantiles to adapt from; calibrate it in per_hour mode "
            "on simulation data first ('rapt calibrate CKPT SIM_NOMINAL'), then adapt"
        )
    scores, obs = _scored_steps(traces, calib.config.warmup_steps)
    sim_q = (np.asarray(rep["score_q50"]), np.asarray(rep["score_qhi"]))
    a, c = _affine(scores, sim_q)
    g = scores.mean(axis=1)[:, None]
    ga, gc = _affine(g, (np.asarray([rep["mean_q50"]]), np.asarray([rep["mean_qhi"]])))
    base = a + c * calib.local_base
    thr = base + c * (calib.local_thr - calib.local_base)
    g_base = float(ga[0] + gc[0] * calib.global_base)
    g_thr = g_base + float(gc[0]) * (calib.global_thr - calib.global_base)
    declared = np.asarray(rep.get("range_declared_mask", np.zeros(len(base))), bool)
    cfg = calib.config
    # minutes of data visit less of the range than an hour of simulation: a wider margin
    margin = max(ADAPT_RANGE_MARGIN, cfg.range_margin)
    d_lo, d_hi = range_bounds(obs, margin, cfg.range_min_width)
    lo = np.where(declared, calib.range_lo, np.minimum(calib.range_lo, d_lo))
    hi = np.where(declared, calib.range_hi, np.maximum(calib.range_hi, d_hi))
    adaptation = {
        "steps": int(scores.shape[0]),
        "minutes": float(sum(len(t[0]) for t in traces) * dt / 60.0),
        "inflation": c.tolist(),
        "offset": a.tolist(),
        "global_inflation": float(gc[0]),
        "global_offset": float(ga[0]),
        "inflated_dims": int((c > 1.0 + 1e-9).sum()),
        "max_inflation": float(c.max()),
    }
    # the held-out figures described the simulation hold-out
    report = calib.report.with_(adaptation=adaptation, held_out=None, tail_check=None)
    return replace(calib, local_base=base, local_thr=thr, global_base=g_base, global_thr=g_thr,
                   range_lo=lo, range_hi=hi, report=report)  # fmt: skip


__all__ = ["adapt_calibration"]
