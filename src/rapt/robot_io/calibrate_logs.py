"""Deployment calibration from verified nominal real logs, with false alarms per hour.

The thresholds are refitted on all the logs (no retraining). The false-alarm rate is measured
honestly by two-fold cross-validation over ``chunk_s`` pieces of the logs: thresholds fitted on
the even chunks count alarm events on the odd ones and vice versa. Each fold's thresholds see
half the data, so the estimate is, if anything, pessimistic for the final calibration. The count
k over H hours gives k / H false alarms per hour and a one-sided Poisson upper bound; a log too
short to show the requested rate at the requested confidence gets a warning (with no alarm at
all, showing r per hour at 95 % takes about 3 / r hours of data).
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import fields, replace
from typing import Any

import numpy as np

from rapt._text import duration
from rapt.calibrate.gates import Calibration, GateConfig, fit_calibration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.errors import ConfigError, DataError
from rapt.monitor.calibrate import calibrate_checkpoint
from rapt.monitor.scorer import Scorer


def poisson_upper_bound(k: int, exposure: float, confidence: float = 0.95) -> float:
    """One-sided upper bound on a Poisson rate after ``k`` events in ``exposure`` (e.g. hours)."""
    if exposure <= 0:
        return math.inf
    alpha = 1.0 - confidence

    def cdf(lam: float) -> float:  # P(X <= k) for X ~ Poisson(lam)
        term, total = math.exp(-lam), math.exp(-lam)
        for j in range(1, k + 1):
            term *= lam / j
            total += term
        return total

    lo, hi = 0.0, max(10.0, 4.0 * (k + 5))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) > alpha else (lo, mid)
    return hi / exposure


def chunk_episodes(episodes: Episodes, chunk_steps: int) -> Episodes:
    """Cut every episode into pieces of ``chunk_steps`` (the last piece keeps the remainder)."""
    obs, act = [], []
    for i, o in enumerate(episodes.obs):
        for a in range(0, o.shape[0], chunk_steps):
            if o.shape[0] - a < 2:
                continue
            obs.append(o[a : a + chunk_steps])
            if episodes.actions is not None:
                act.append(episodes.actions[i][a : a + chunk_steps])
    return Episodes(
        obs=obs,
        dim_names=episodes.dim_names,
        actions=act or None,
        action_names=episodes.action_names,
        dt=episodes.dt,
        source=episodes.source,
    )


def _alarm_events(risk: np.ndarray) -> int:
    on = risk > 1.0
    return int(on[0] + np.sum(on[1:] & ~on[:-1])) if on.size else 0


def recalibration_config(ckpt: Checkpoint, **given: Any) -> tuple[GateConfig, list[str]]:
    """The checkpoint's gate configuration with only the settings given (not None) replaced.

    A recalibration never resets a setting chosen earlier (range off, persistence, ...); fields
    GateConfig gains later pass through untouched. Returns the config and the changed names.
    """
    base = Calibration.from_dict(ckpt.calibration).config if ckpt.calibration else GateConfig()
    known = {f.name for f in fields(GateConfig)}
    changes = {k: v for k, v in given.items() if v is not None}
    unknown = sorted(set(changes) - known)
    if unknown:  # an option this GateConfig cannot take would be dropped silently
        raise ConfigError(
            f"gate option(s) {unknown} are not gate settings here; known: {sorted(known)}"
        )
    cfg = replace(base, **changes)
    if "target_far" in changes and cfg.mode != "target_far":
        raise ConfigError(
            f"--target-far {changes['target_far']:g} only acts in target_far mode and the gates "
            f"are in {cfg.mode} mode; add --mode target_far or leave --target-far out"
        )
    return cfg, sorted(changes)


def calibrate_from_logs(
    ckpt: Checkpoint,
    nominal: Episodes,
    config: GateConfig | None = None,
    target_per_hour: float = 1.0,
    confidence: float = 0.95,
    chunk_s: float = 10.0,
) -> tuple[Checkpoint, dict[str, Any]]:
    """Refit the gates on ``nominal`` (verified nominal logs) and report false alarms per hour.

    ``config`` None keeps the gate configuration of the checkpoint's existing calibration.
    """
    cfg = config or recalibration_config(ckpt)[0]
    if not target_per_hour > 0:
        raise ConfigError(f"target_per_hour={target_per_hour}; must be > 0 (e.g. 1)")
    if not 0 < confidence < 1:
        raise ConfigError(f"confidence={confidence}; must be in (0, 1), e.g. 0.95")
    chunk_steps = max(cfg.warmup_steps + 2, int(round(chunk_s / nominal.dt)))
    chunks = chunk_episodes(nominal, chunk_steps)
    if len(chunks) < 2:
        raise DataError(
            f"{nominal.source}: {nominal.n_steps * nominal.dt:.1f} s of nominal data "
            f"give {len(chunks)} chunk of {chunk_s:g} s; record longer runs or lower "
            "--chunk-s"
        )
    traces = Scorer(ckpt).score_episodes(chunks)
    folds = [list(range(0, len(traces), 2)), list(range(1, len(traces), 2))]
    events, steps = 0, 0
    # each fold uses the same rule as the final calibration, declared envelope included, so the
    # count measures the gates that will be deployed
    envelope = ckpt.channel_schema().envelope()
    for fit_idx, test_idx in (folds, folds[::-1]):
        cal = fit_calibration(
            [traces[i] for i in fit_idx], ckpt.dim_names, cfg, envelope=envelope, dt=nominal.dt
        )
        for i in test_idx:
            scores, obs, valid = traces[i]
            v = valid.copy()
            v[: cfg.warmup_steps] = False
            events += _alarm_events(cal.episode_risk(scores, obs, v))
            steps += scores.shape[0]
    hours = steps * nominal.dt / 3600.0
    with warnings.catch_warnings():  # the report below says it with the cross-validated count
        warnings.filterwarnings("ignore", ".* of nominal calibration data: the boundary")
        ckpt, calib = calibrate_checkpoint(ckpt, nominal, cfg)
    needed_h = -math.log(1.0 - confidence) / target_per_hour
    report: dict[str, Any] = {
        "source": nominal.source,
        "segments": len(nominal),
        "minutes": hours * 60.0,
        "chunks": len(chunks),
        "chunk_s": chunk_s,
        "cv_false_alarms": events,
        "false_alarms_per_hour": events / hours,
        "false_alarms_per_hour_upper": poisson_upper_bound(events, hours, confidence),
        "confidence": confidence,
        "target_per_hour": target_per_hour,
        "hours_needed_for_target": needed_h,
        "calibration": {k: calib.report[k] for k in ("n_episodes", "n_steps") if k in calib.report},
    }
    if hours < needed_h:
        report["warning"] = (
            f"{duration(hours * 3600)} of nominal data cannot show at most {target_per_hour:g} false "
            f"alarm(s) per hour at {confidence:.0%} confidence: even with no alarm that needs "
            f"{needed_h:.1f} h; record more verified nominal operation"
        )
    elif report["false_alarms_per_hour_upper"] > target_per_hour:
        report["warning"] = (
            f"the {confidence:.0%} upper bound {report['false_alarms_per_hour_upper']:.2f} false "
            f"alarms per hour exceeds the target {target_per_hour:g}; widen the gates (--k-local, "
            "--k-global) or record more nominal data"
        )
    calib_dict = ckpt.calibration
    calib_dict["report"]["deployment"] = report
    return ckpt.with_calibration(calib_dict), report


def load_logs(
    logs: Sequence[str | os.PathLike],
    ckpt: Checkpoint,
    mapping,
    max_gap_ms=None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Episodes:
    """Read several logs (each cut to the window ``start_s``-``end_s``) into one nominal set."""
    from rapt.robot_io.score import load_log

    sets = [load_log(p, ckpt, mapping, max_gap_ms, start_s, end_s).episodes for p in logs]
    eps = Episodes.concat(sets)
    eps.source = ", ".join(str(p) for p in logs)
    return eps
