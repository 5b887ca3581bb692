"""Calibrate a checkpoint on nominal episodes (and adapt it to a deployment), without retraining.

This sits above :mod:`rapt.calibrate` (the gates and tail models, which work on score traces)
because it scores the episodes with the deploy runtime (:class:`rapt.monitor.scorer.Scorer`), so
the calibration sees exactly the scores the monitor will compute.
"""

from __future__ import annotations

import warnings

import numpy as np

from rapt.calibrate.adapt import adapt_calibration
from rapt.calibrate.gates import Calibration, GateConfig, fit_calibration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.data.splits import split_indices
from rapt.errors import DataError
from rapt.monitor.scorer import Scorer
from rapt.monitor.staleness import StalenessGuard

HOLDOUT_FRACTION = {"per_hour": 0.3, "target_far": 0.5, "envelope": 0.0}
"""Default share of the nominal episodes held out to check (per_hour) or choose (target_far) the
operating point."""


def _nominal(episodes: Episodes) -> tuple[Episodes, int]:
    keep = np.flatnonzero(episodes.labels == 0)
    if keep.size == 0:
        raise DataError(f"{episodes.source}: no nominal episodes (all are labelled anomalous)")
    return episodes.select(keep), len(episodes) - keep.size


def _split(traces: list, fraction: float, seed: int) -> tuple[list, list | None]:
    n = len(traces)
    if fraction <= 0 or n < 4:
        return traces, None
    perm = np.random.default_rng(seed).permutation(n)
    n_hold = min(n - 1, max(1, int(round(fraction * n))))
    return [traces[i] for i in perm[n_hold:]], [traces[i] for i in perm[:n_hold]]


def calibrate_checkpoint(
    ckpt: Checkpoint,
    nominal: Episodes,
    config: GateConfig | None = None,
    holdout_fraction: float | None = None,
    seed: int = 0,
    declared_envelope: bool = True,
) -> tuple[Checkpoint, Calibration]:
    """Score ``nominal`` episodes and fit the gates; returns the checkpoint with the calibration.

    A share of the episodes (``holdout_fraction``; by default 30 % in ``per_hour`` mode, 50 % in
    ``target_far`` mode) is held out: per-hour calibrations report the false-alarm rate measured
    on it, target-FAR calibrations choose their operating point on it, so neither is measured on
    the data that set the thresholds. Episodes labelled anomalous are left out (and counted).
    ``declared_envelope``: the range gate uses the checkpoint's declared channel envelope where
    there is one (off: observed ranges everywhere, for the ablation).
    """
    cfg = config or GateConfig()
    nominal, dropped = _nominal(nominal)
    traces = Scorer(ckpt).score_episodes(nominal)
    fraction = HOLDOUT_FRACTION[cfg.mode] if holdout_fraction is None else holdout_fraction
    fit_on, holdout = _split(traces, fraction, seed)
    schema = ckpt.channel_schema()
    envelope = schema.envelope() if declared_envelope else None
    exogenous = np.isin(np.arange(len(ckpt.dim_names)), schema.indices("command"))
    calib = fit_calibration(fit_on, ckpt.dim_names, cfg, holdout=holdout, envelope=envelope,
                            dt=ckpt.dt, exogenous=exogenous)  # fmt: skip
    _finish(calib, nominal, dropped)
    if calib.report.warning:
        warnings.warn(calib.report.warning, RuntimeWarning, stacklevel=2)
    return ckpt.with_calibration(calib), calib


def adapt_checkpoint(
    ckpt: Checkpoint,
    deployment: Episodes,
    holdout_fraction: float = 0.3,
    seed: int = 0,
) -> tuple[Checkpoint, Calibration]:
    """Adapt a calibrated checkpoint to minutes of nominal ``deployment`` data (see
    :mod:`rapt.calibrate.adapt`); the held-out share measures the adapted false-alarm rate."""
    base = ckpt.require_calibration()
    deployment, dropped = _nominal(deployment)
    traces = Scorer(ckpt).score_episodes(deployment)
    fit_on, holdout = _split(traces, holdout_fraction, seed)
    calib = adapt_calibration(base, fit_on, dt=ckpt.dt)
    if holdout:
        from rapt.calibrate.per_hour import validate

        calib.report = validate(calib, holdout, ckpt.dt)
    _finish(calib, deployment, dropped)
    return ckpt.with_calibration(calib), calib


def _finish(calib: Calibration, nominal: Episodes, dropped: int) -> None:
    calib.staleness = StalenessGuard().fit(nominal).to_dict()
    calib.report = calib.report.with_(source=nominal.source, dropped_anomalous=int(dropped),
                                      seconds=float(nominal.n_steps * nominal.dt))


__all__ = ["adapt_checkpoint", "calibrate_checkpoint", "split_indices"]
