"""Deployment calibration from verified nominal real logs, with false alarms per hour.

The thresholds are refitted on all the logs (no retraining). The false-alarm rate is measured
honestly by ten-fold cross-validation over ``chunk_s`` pieces of the logs
(:func:`rapt.monitor.calibrate.cross_validate`): the alarm events of each fold's pieces are
counted with thresholds fitted on the other pieces, which see 90 % of the data. The count
k over H hours gives k / H false alarms per hour and a one-sided Poisson upper bound; a log too
short to show the requested rate at the requested confidence gets a warning (with no alarm at
all, showing r per hour at 95 % takes about 3 / r hours of data). Alarm events, the bound and
the exposure needed are those of :mod:`rapt.calibrate.alarms`, as everywhere else.

The gate settings, the target rate and the confidence are the :class:`GateConfig`'s: one set,
whatever the data (``rapt calibrate`` on episodes or on logs).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

from rapt._text import duration
from rapt.calibrate.alarms import exposure_needed
from rapt.calibrate.gates import GateConfig
from rapt.calibrate.report import DeploymentReport
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.errors import DataError
from rapt.monitor.calibrate import calibrate_checkpoint, cross_validate, recalibration_config
from rapt.monitor.scorer import Scorer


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


def calibrate_from_logs(
    ckpt: Checkpoint,
    nominal: Episodes,
    config: GateConfig | None = None,
    chunk_s: float = 10.0,
) -> tuple[Checkpoint, DeploymentReport]:
    """Refit the gates on ``nominal`` (verified nominal logs) and report false alarms per hour.

    ``config`` None keeps the gate configuration of the checkpoint's existing calibration; its
    ``target_per_hour`` is the rate the report checks, at its ``confidence``.
    """
    cfg = config or recalibration_config(ckpt)[0]
    target_per_hour, confidence = cfg.target_per_hour, cfg.confidence
    chunk_steps = max(cfg.warmup_steps + 2, int(round(chunk_s / nominal.dt)))
    chunks = chunk_episodes(nominal, chunk_steps)
    if len(chunks) < 2:
        raise DataError(
            f"{nominal.source}: {nominal.n_steps * nominal.dt:.1f} s of nominal data "
            f"give {len(chunks)} chunk of {chunk_s:g} s; record longer runs or lower "
            "--chunk-s"
        )
    # each fold uses the same rule as the final calibration (declared envelope, commands out of
    # the model gates), so the count measures the gates that will be deployed
    rate = cross_validate(ckpt, Scorer(ckpt).score_episodes(chunks), cfg).rate
    hours = rate.hours
    with warnings.catch_warnings():  # the report below says it with the cross-validated count
        warnings.filterwarnings("ignore", ".* of nominal calibration data: the boundary")
        ckpt, calib = calibrate_checkpoint(ckpt, nominal, cfg)
    needed_h = exposure_needed(target_per_hour, confidence)
    warning = None
    if hours < needed_h:
        warning = (
            f"{duration(hours * 3600)} of nominal data cannot show at most {target_per_hour:g} false "
            f"alarm(s) per hour at {confidence:.0%} confidence: even with no alarm that needs "
            f"{needed_h:.1f} h; record more verified nominal operation"
        )
    elif rate.upper_bound > target_per_hour:
        warning = (
            f"the {confidence:.0%} upper bound {rate.upper_bound:.2f} false alarms per hour "
            f"exceeds the target {target_per_hour:g}; widen the gates (--k-local, --k-global, "
            "--persistence) or record more nominal data"
        )
    report = DeploymentReport(
        source=str(nominal.source), segments=len(nominal), chunks=len(chunks), chunk_s=chunk_s,
        rate=rate, target_per_hour=target_per_hour, warning=warning,
        calibration={"n_episodes": calib.report.n_episodes, "n_steps": calib.report.n_steps},
    )
    calib.report = calib.report.with_(deployment=report)
    return ckpt.with_calibration(calib), report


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
