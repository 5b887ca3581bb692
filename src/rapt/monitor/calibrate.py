"""Calibrate a checkpoint on nominal episodes (and adapt it to a deployment), without retraining.

This sits above :mod:`rapt.calibrate` (the gates and tail models, which work on score traces)
because it scores the episodes with the deploy runtime (:class:`rapt.monitor.scorer.Scorer`), so
the calibration sees exactly the scores the monitor will compute.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from rapt.calibrate.adapt import adapt_calibration
from rapt.calibrate.alarms import AlarmRate, count_alarms
from rapt.calibrate.gates import Calibration, GateConfig, fit_calibration, updated_config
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
    """The episodes of nominal operation, and how many others were left out: those labelled
    anomalous and those recorded as ending in a fall (``meta["fell"]``). A fall's last seconds
    are far outside nominal operation; a single one among minutes of deployment runs would set
    the upper score quantiles that adaptation matches, and blunt every gate."""
    meta = episodes.meta or [{}] * len(episodes)
    fell = np.array([bool(m.get("fell", False)) for m in meta], bool)
    keep = np.flatnonzero((episodes.labels == 0) & ~fell)
    if keep.size == 0:
        raise DataError(f"{episodes.source}: no nominal episodes (all are labelled anomalous or "
                        "end in a fall)")  # fmt: skip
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
    the data that set the thresholds. Episodes labelled anomalous or ending in a fall are left out (and counted).
    ``declared_envelope``: the range gate uses the checkpoint's declared channel envelope where
    there is one (off: observed ranges everywhere, for the ablation).
    """
    cfg = config or GateConfig()
    nominal, dropped = _nominal(nominal)
    traces = Scorer(ckpt).score_episodes(nominal)
    calib = fit_traces(ckpt, traces, cfg, holdout_fraction, seed, declared_envelope)
    _finish(calib, nominal, dropped)
    if calib.report.warning:
        warnings.warn(calib.report.warning, RuntimeWarning, stacklevel=2)
    return ckpt.with_calibration(calib), calib


def recalibration_config(ckpt: Checkpoint, **given: Any) -> tuple[GateConfig, list[str]]:
    """The checkpoint's gate configuration (the defaults when uncalibrated) with only the
    settings given (not None) replaced (:func:`rapt.calibrate.gates.updated_config`): a
    recalibration, on episodes or on logs, never resets a setting chosen earlier."""
    return updated_config(ckpt.calibration.config if ckpt.calibration is not None else None,
                          **given)  # fmt: skip


def fit_traces(
    ckpt: Checkpoint,
    traces: list,
    config: GateConfig,
    holdout_fraction: float | None = None,
    seed: int = 0,
    declared_envelope: bool = True,
) -> Calibration:
    """The gates fitted on score ``traces`` of ``ckpt``: the rule of :func:`calibrate_checkpoint`
    (its hold-out share, the declared envelope, commands out of the model gates), so that a
    cross-validation fold (:func:`cross_validate`) measures the gates that will be deployed."""
    fraction = HOLDOUT_FRACTION[config.mode] if holdout_fraction is None else holdout_fraction
    fit_on, holdout = _split(traces, fraction, seed)
    schema = ckpt.channel_schema()
    envelope = schema.envelope() if declared_envelope else None
    exogenous = np.isin(np.arange(len(ckpt.dim_names)), schema.indices("command"))
    return fit_calibration(fit_on, ckpt.dim_names, config, holdout=holdout, envelope=envelope,
                           dt=ckpt.dt, exogenous=exogenous,
                           mirror=schema.mirrors() if declared_envelope else None)  # fmt: skip


MAX_FOLDS = 10
"""Folds of :func:`cross_validate` (fewer when there are fewer pieces)."""


@dataclass(frozen=True)
class CrossValidated:
    """Alarm events of pieces scored by gates fitted without them (:func:`cross_validate`)."""

    rate: AlarmRate
    folds: int
    flagged_steps: int
    steps: int
    piece_events: tuple[int, ...] = ()
    """Alarm events of each piece, in the order given."""


def cross_validate(ckpt: Checkpoint, traces: list, config: GateConfig,
                   folds: int = MAX_FOLDS) -> CrossValidated:  # fmt: skip
    """K-fold cross-validated false alarms over score ``traces`` (pieces of nominal operation).

    The pieces, in time order, are cut into K contiguous blocks (K = ``folds``, at most the
    number of pieces); each block is scored by gates fitted, with the deployed rule
    (:func:`fit_traces`), on all the other pieces. Contiguous blocks, because neighbouring
    pieces are alike: a piece scored beside its own neighbour in the fit would be scored by gates
    that have seen it, where deployment meets later, unseen operation. A fold fits on all its
    pieces (a per-hour hold-out only checks a fit, which the fold itself does), except in
    ``target_far`` mode, where the hold-out chooses the operating point. With ten folds every fit
    sees 90 % of the data, close to the final calibration on all of it, so the estimate is not
    inflated the way a two-fold split's is: gates fitted on half the pieces are tighter (their
    maxima and tails are seen on half the data)."""
    if len(traces) < 2:
        raise DataError(f"{len(traces)} piece(s) of nominal data: cross-validation needs two")
    k = max(2, min(folds, len(traces)))
    # a per-hour hold-out only checks the fit (the fold is that check); a target-FAR hold-out
    # chooses the operating point, so it is part of the rule
    fraction = HOLDOUT_FRACTION["target_far"] if config.mode == "target_far" else 0.0
    rate, flagged, steps = None, 0, 0
    per_piece = [0] * len(traces)
    for block in np.array_split(np.arange(len(traces)), k):
        held = set(block.tolist())
        test = [traces[i] for i in block]
        fit = [t for i, t in enumerate(traces) if i not in held]
        with warnings.catch_warnings():  # short folds warn; the caller reports the result once
            warnings.simplefilter("ignore")
            cal = fit_traces(ckpt, fit, config, holdout_fraction=fraction)
        streams = cal.stream(test)
        for i, r in zip(block, streams):
            piece = count_alarms([r], ckpt.dt, config.event_gap_s, config.confidence)
            per_piece[i] = piece.events
            rate = piece if rate is None else rate + piece
        flagged += sum(int((r["risk"] > 1.0).sum()) for r in streams)
        steps += sum(int(r["risk"].size) for r in streams)
    return CrossValidated(rate, k, flagged, steps, tuple(per_piece))


def adapt_checkpoint(
    ckpt: Checkpoint,
    deployment: Episodes,
    holdout_fraction: float = 0.3,
    seed: int = 0,
) -> tuple[Checkpoint, Calibration]:
    """Adapt a calibrated checkpoint to minutes of nominal ``deployment`` data (see
    :mod:`rapt.calibrate.adapt`); the held-out share measures the adapted false-alarm rate."""
    base = ckpt.require_calibration()
    fit_on, holdout, deployment, dropped = deployment_traces(ckpt, deployment, holdout_fraction,
                                                             seed)  # fmt: skip
    calib = adapt_calibration(base, fit_on, dt=ckpt.dt)
    if holdout:
        from rapt.calibrate.per_hour import validate

        calib.report = validate(calib, holdout, ckpt.dt)
    _finish(calib, deployment, dropped)
    return ckpt.with_calibration(calib), calib


def deployment_traces(ckpt: Checkpoint, deployment: Episodes, holdout_fraction: float = 0.3,
                      seed: int = 0) -> tuple[list, list | None, Episodes, int]:  # fmt: skip
    """The deployment runs :func:`adapt_checkpoint` adapts on: the nominal ones (not labelled
    anomalous, not ending in a fall) scored by ``ckpt``, split into (fit, holdout); with the
    nominal episodes and the number left out."""
    deployment, dropped = _nominal(deployment)
    traces = Scorer(ckpt).score_episodes(deployment)
    fit_on, holdout = _split(traces, holdout_fraction, seed)
    return fit_on, holdout, deployment, dropped


def _finish(calib: Calibration, nominal: Episodes, dropped: int) -> None:
    calib.staleness = StalenessGuard().fit(nominal).to_dict()
    calib.report = calib.report.with_(source=nominal.source, dropped_anomalous=int(dropped),
                                      seconds=float(nominal.n_steps * nominal.dt))


__all__ = ["CrossValidated", "adapt_checkpoint", "calibrate_checkpoint", "cross_validate",
           "deployment_traces", "fit_traces", "recalibration_config", "split_indices"]
