"""Refit a checkpoint's thresholds on nominal data, without retraining."""

from __future__ import annotations

import numpy as np

from rapt.calibrate.gates import Calibration, GateConfig, fit_calibration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.data.splits import split_indices
from rapt.errors import DataError
from rapt.monitor.scorer import Scorer
from rapt.monitor.staleness import StalenessGuard


def calibrate_checkpoint(
    ckpt: Checkpoint,
    nominal: Episodes,
    config: GateConfig | None = None,
    holdout_fraction: float = 0.5,
    seed: int = 0,
) -> tuple[Checkpoint, Calibration]:
    """Score ``nominal`` episodes and fit the gates; returns the checkpoint with the calibration.

    In ``target_far`` mode the episodes are split: ``1 - holdout_fraction`` set the envelope,
    the rest choose the operating point, so the reported false-alarm rate is not measured on the
    data that set the envelope. Episodes labelled anomalous are left out (and counted).
    """
    cfg = config or GateConfig()
    keep = np.flatnonzero(nominal.labels == 0)
    if keep.size == 0:
        raise DataError(f"{nominal.source}: no nominal episodes (all are labelled anomalous)")
    dropped = len(nominal) - keep.size
    nominal = nominal.select(keep)
    scorer = Scorer(ckpt)
    traces = scorer.score_episodes(nominal)
    holdout = None
    if cfg.mode == "target_far" and len(traces) >= 4:
        n = len(traces)
        perm = np.random.default_rng(seed).permutation(n)
        n_hold = min(n - 1, max(1, int(round(holdout_fraction * n))))
        holdout = [traces[i] for i in perm[:n_hold]]
        traces = [traces[i] for i in perm[n_hold:]]
    calib = fit_calibration(traces, ckpt.dim_names, cfg, holdout=holdout)
    calib.staleness = StalenessGuard().fit(nominal).to_dict()
    calib.report["source"] = nominal.source
    calib.report["dropped_anomalous"] = int(dropped)
    calib.report["seconds"] = float(nominal.n_steps * nominal.dt)
    return ckpt.with_calibration(calib.to_dict()), calib


__all__ = ["calibrate_checkpoint", "split_indices"]
