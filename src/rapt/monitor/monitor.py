"""Streaming monitors: :class:`BatchMonitor` for N parallel streams, :class:`Monitor` for one.

Never raises inside the control loop: bad input (NaN, Inf, wrong shape) gives a flagged verdict,
the stream keeps its recurrent state, and the next good step is scored normally.

:class:`Monitor` steps good input with the fused numba kernel (:mod:`rapt.monitor.fused`) when
numba is installed (``backend="auto"``); everything else, and ``backend="numpy"``, takes the checked
numpy step of :class:`BatchMonitor`, which stays the reference. ``RAPT_MONITOR_BACKEND=numpy`` (or
``fused``) in the environment decides what ``auto`` picks.
"""

from __future__ import annotations

import importlib.util
import os
import warnings
from dataclasses import dataclass

import numpy as np

from rapt.calibrate.gates import Calibration
from rapt.calibrate.rule import RuleState, decide, fired_dims
from rapt.checkpoint import Checkpoint
from rapt.errors import ConfigError, NotFittedError
from rapt.monitor.scorer import Scorer
from rapt.monitor.verdict import Verdict

BACKENDS = ("auto", "numpy", "fused")
BACKEND_ENV = "RAPT_MONITOR_BACKEND"
_FAST_HINT = "pip install 'rapt-monitor[fast]'"


def _numba_available() -> bool:
    return importlib.util.find_spec("numba") is not None


@dataclass
class BatchVerdict:
    """Decisions for N streams; arrays have leading dimension N."""

    is_anomaly: np.ndarray  # (N,) bool
    risk: np.ndarray  # (N,) float
    local: np.ndarray  # (N,) gate risks
    global_: np.ndarray
    range_: np.ndarray
    cusum: np.ndarray
    scores: np.ndarray  # (N, D)
    warmup: np.ndarray  # (N,) bool
    scored: np.ndarray  # (N,) bool: the model gates were evaluated
    bad_input: np.ndarray  # (N,) bool
    reason: list[str | None]


def _staleness_guard(calibration: Calibration):
    """The calibration's fitted :class:`~rapt.monitor.staleness.StalenessGuard` (one stream)."""
    from rapt.monitor.staleness import StalenessGuard

    if calibration.staleness is None:
        raise NotFittedError("calibration has no staleness statistics; run 'rapt calibrate' again")
    return StalenessGuard.from_dict(calibration.staleness)


class BatchMonitor:
    """Monitor N parallel environments, with per-environment resets."""

    def __init__(self, scorer: Scorer, calibration: Calibration, num_envs: int = 1,
                 check_staleness: bool = False) -> None:
        self.scorer = scorer
        self.calibration = calibration
        self.num_envs = num_envs
        self.dim_names = scorer.dim_names
        self.state = scorer.init_state(num_envs)
        self.rule = calibration.rule()
        self.rule_state = RuleState.zeros(num_envs, self.rule)
        """Persistence ring, latch and CUSUM sums (:class:`rapt.calibrate.rule.RuleState`)."""
        self._dims = scorer.obs_dim
        self._adims = scorer.cfg.action_dim if scorer.dynamics else 0
        self._safe_obs = scorer.mean.astype(np.float32)
        self._safe_act = scorer.a_mean if scorer.a_mean is not None else None
        self.staleness = None
        """With ``check_staleness``: the staleness guard streaming every environment (a channel
        frozen for longer than in nominal calibration alarms, with the reason); else None."""
        if check_staleness:
            self.staleness = _staleness_guard(calibration).for_streams(num_envs)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, num_envs: int = 1,
                        check_staleness: bool = False) -> BatchMonitor:
        """Load a calibrated checkpoint directory, or an exported ``.onnx`` (onnxruntime backend).
        ``check_staleness``: also run the staleness guard on every environment (the single-robot
        :class:`Monitor` runs it by default)."""
        if str(path).endswith(".onnx"):
            from rapt.monitor.scorer import OnnxScorer

            scorer = OnnxScorer(path)
            cal = scorer.contract["calibration"]
            if cal is None:
                raise NotFittedError(f"{path}: exported from an uncalibrated checkpoint; "
                                     "calibrate it and export again")
            return cls(scorer, Calibration.from_dict(cal), num_envs, check_staleness)
        ckpt = Checkpoint.load(path)
        return cls(Scorer(ckpt), ckpt.require_calibration(path), num_envs, check_staleness)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Reset all streams, or those where ``mask`` (N,) is True (state, warm-up, alarms)."""
        sel = slice(None) if mask is None else np.asarray(mask, bool)
        self.state.reset(None if mask is None else sel)
        self.rule_state.reset(sel)
        if self.staleness is not None:
            self.staleness.reset(mask)

    def clear(self, mask: np.ndarray | None = None) -> None:
        """Clear latched alarms (all streams, or where ``mask`` is True); the state is kept."""
        self.rule_state.latched[slice(None) if mask is None else np.asarray(mask, bool)] = False

    def _check(self, x, width: int, what: str) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
        n = self.num_envs
        reasons: list[str | None] = [None] * n
        try:
            raw = np.asarray(x)
            # numbers only: strings, objects and complex values are refused, not coerced
            arr = raw.astype(np.float32) if raw.dtype.kind in "biuf" else None
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape not in ((n, width), (width,) if n == 1 else (n, width)):
            shape = None if arr is None else arr.shape
            msg = f"{what} has shape {shape}; expected ({n}, {width})"
            if arr is None:
                kind = type(x).__name__ if not hasattr(x, "dtype") else f"dtype {x.dtype}"
                msg = f"{what} is not numeric ({kind}); expected ({n}, {width}) numbers"
            return np.zeros((n, width), np.float32), np.ones(n, bool), [msg] * n
        arr = arr.reshape(n, width)
        bad = ~np.isfinite(arr).all(axis=1)
        for i in np.flatnonzero(bad):
            j = np.flatnonzero(~np.isfinite(arr[i]))
            kind = "NaN" if np.isnan(arr[i, j]).any() else "Inf"
            reasons[i] = f"{what} has {kind} in {len(j)} dimension(s), first index {int(j[0])}"
        return arr, bad, reasons

    def step(self, obs, actions=None, reset: np.ndarray | None = None,
             missing: np.ndarray | None = None) -> BatchVerdict:  # fmt: skip
        """Score one step of every stream. obs: (N, D) physical units, actions: (N, A).

        ``missing`` (N, D) or (D,) bool, for a model trained with channel masking
        (``Scorer.channel_mask``): channels whose value is a stand-in at this step (a
        substituted sensor fed the prediction); they are scored as given. A ConfigError for any other model."""
        with np.errstate(all="ignore"):  # overflow in bad input is flagged, not warned about
            return self._step(obs, actions, reset, missing)

    def _step(self, obs, actions, reset, missing=None) -> BatchVerdict:
        if reset is not None:
            self.reset(reset)
        obs, bad, reasons = self._check(obs, self._dims, "obs")
        if self._adims:
            if actions is None:
                act, abad = np.zeros((self.num_envs, self._adims), np.float32), np.ones(self.num_envs, bool)
                areasons = ["action missing: the forward-dynamics monitor needs step(obs, action)"] * self.num_envs
            else:
                act, abad, areasons = self._check(actions, self._adims, "action")
            reasons = [r or a for r, a in zip(reasons, areasons)]
            bad = bad | abad
        else:
            act = None
        if bad.any():  # keep the arithmetic finite; those rows are flagged and not applied
            obs = np.where(bad[:, None], self._safe_obs, obs)
            if act is not None:
                act = np.where(bad[:, None], self._safe_act, act)
        t_before = self.state.t.copy()
        scores, valid, finite = self.scorer.step(obs, act, self.state, active=~bad, missing=missing)
        overflow = ~finite & ~bad
        if overflow.any():
            for i in np.flatnonzero(overflow):
                reasons[i] = "obs out of numeric range: the network overflowed; state kept"
            bad = bad | overflow
        warm = t_before < self.rule.warmup
        valid &= ~warm
        dec = decide(self.rule, self.rule_state, scores, obs, valid, bad, t_before)
        self.last_decision = dec
        """The last step's full :class:`rapt.calibrate.rule.Decision` (per-dimension risks)."""
        alarm, risk = dec.alarm, dec.risk
        if self.staleness is not None:
            stale = self.staleness.step_batch(obs, active=~bad)
            if any(stale):
                alarm = alarm | np.array([r is not None for r in stale])
                reasons = [r or q for r, q in zip(reasons, stale)]
        return BatchVerdict(
            is_anomaly=alarm,
            risk=risk,
            local=dec.local,
            global_=dec.global_,
            range_=dec.range_,
            cusum=dec.cusum,
            scores=scores,
            warmup=warm,
            scored=valid,
            bad_input=bad,
            reason=reasons,
        )


class Monitor:
    """The streaming monitor for one robot: ``reset()``, then ``step(obs, action)`` at 50 Hz.

    ``backend``: ``fused`` runs each good step as one compiled numba kernel (needs
    ``pip install 'rapt-monitor[fast]'``); ``numpy`` the reference numpy step; ``auto`` (default)
    ``fused`` when numba is importable and the scorer has a checkpoint's weights, else ``numpy``
    (the environment variable ``RAPT_MONITOR_BACKEND`` overrides ``auto``). Both give the same
    verdicts; scores agree to float32 rounding. :attr:`backend` says which one runs.
    """

    def __init__(
        self, batch: BatchMonitor, check_staleness: bool | None = None, backend: str = "auto",
        check_latency: bool = False,
    ) -> None:
        if batch.num_envs != 1:
            raise ValueError("Monitor wraps a single-stream BatchMonitor")
        self._batch = batch
        self.dim_names = batch.dim_names
        self.calibration = batch.calibration
        # one guard per stream, the monitor's (it also checks timestamps): a batch's is taken over
        owned, batch.staleness = batch.staleness, None
        if check_staleness is None:  # on wherever the calibration measured its nominal runs
            check_staleness = batch.calibration.staleness is not None
        self._guard = (owned or _staleness_guard(batch.calibration)) if check_staleness else None
        self._latency = None
        if check_latency:
            self._latency = _latency_detector(batch)
        self._fused = None
        self.backend = self._start_backend(backend)
        if self.backend == "fused" and self._guard is not None:
            self._guard.use_kernel()

    def _start_backend(self, backend: str) -> str:
        if backend not in BACKENDS:
            raise ConfigError(f"backend={backend!r}; choose one of {', '.join(BACKENDS)}")
        checked = self._batch.scorer.runtime  # "numpy", or "onnxruntime" for an exported .onnx
        if backend == "auto":
            env = os.environ.get(BACKEND_ENV, "").strip().lower()
            if env not in ("", *BACKENDS):
                raise ConfigError(f"{BACKEND_ENV}={env!r}; choose one of {', '.join(BACKENDS)}")
            backend = env or "auto"
        if backend == "numpy":
            return checked
        if checked != "numpy":  # an exported .onnx: no weights to fuse
            if backend == "fused":
                raise ConfigError(
                    "backend='fused' needs a checkpoint directory; an exported .onnx "
                    "runs on onnxruntime (use backend='auto' or 'numpy')"
                )
            return checked
        if not _numba_available():
            if backend == "fused":
                raise ConfigError(
                    f"backend='fused' needs numba, which is not installed: {_FAST_HINT} "
                    "(or use backend='numpy')"
                )
            return checked
        try:
            from rapt.monitor.fused import FusedStep

            b = self._batch
            self._fused = FusedStep(b.scorer, b.rule, b.state, b.rule_state)
        except Exception as exc:
            if backend == "fused":
                raise ConfigError(
                    f"the fused backend failed to start ({type(exc).__name__}: {exc}); "
                    "use backend='numpy'"
                ) from exc
            warnings.warn(
                f"fused monitor backend unavailable ({type(exc).__name__}: {exc}); using numpy",
                RuntimeWarning,
                stacklevel=3,
            )
            return checked
        return "fused"

    @classmethod
    def from_checkpoint(
        cls, path: str | os.PathLike, check_staleness: bool | None = None, backend: str = "auto",
        check_latency: bool = False,
    ) -> Monitor:
        """Load a calibrated checkpoint directory (see :mod:`rapt.checkpoint`) or exported ``.onnx``.

        With ``check_staleness`` a channel frozen for longer than in any nominal calibration
        episode, or a timestamp that does not advance, is flagged as a data-quality anomaly;
        ``None`` (default) turns it on wherever the calibration has the statistics (every
        ``rapt calibrate`` and adaptation fits them), ``False`` turns it off.
        With ``check_latency`` a reading that replays an earlier one on every sensor channel (a
        stalled state estimate: :mod:`rapt.monitor.latency`) is flagged on the step it arrives,
        and :attr:`latency_lag` says how late the input is. Only for streams sampled at the
        control rate: a log resampled from slower topics repeats readings by construction.
        ``backend``: ``auto``, ``fused`` or ``numpy`` (see :class:`Monitor`).
        """
        return cls(BatchMonitor.from_checkpoint(path, num_envs=1), check_staleness, backend,
                   check_latency)  # fmt: skip

    @property
    def channel_mask(self) -> bool:
        """The model was trained with channel masking: :meth:`step` takes ``missing`` channels."""
        return bool(getattr(self._batch.scorer, "channel_mask", False))

    @property
    def latency_lag(self) -> int | None:
        """Control steps the input is late by, from replayed readings (``check_latency``; None
        when off)."""
        return None if self._latency is None else self._latency.lag

    def reset(self) -> None:
        """Start a new episode: clears the recurrent state and the warm-up counter."""
        self._batch.reset()
        if self._guard is not None:
            self._guard.reset()
        if self._latency is not None:
            self._latency.reset()

    def clear(self) -> None:
        """Clear a latched alarm (with ``latch=True`` calibration) without resetting the state."""
        self._batch.clear()

    @property
    def scorer(self) -> Scorer:
        """The scoring backend (normalisation and network); its :meth:`~Scorer.init_state` gives
        a recurrent state of its own, apart from the monitor's."""
        return self._batch.scorer

    def predict_next(self, out: np.ndarray | None = None) -> np.ndarray | None:
        """The model's predicted mean of the next observation, (D,) float32 physical units.

        None before the first prediction after a reset, and for reconstruction models (they
        predict nothing ahead). ``out`` (D,) float32 receives it without allocating.
        """
        mu = self._prediction(0)
        if mu is None:
            return None
        s = self._batch.scorer
        if out is None:
            out = np.empty(mu.shape[0], np.float32)
        np.multiply(mu, s.std, out=out)
        out += s.mean
        return out

    def prediction_std(self, out: np.ndarray | None = None) -> np.ndarray | None:
        """The model's predicted standard deviation of the next observation, (D,) physical units
        (``exp(log_var / 2)`` times the normalisation scale); None where :meth:`predict_next` is."""
        lv = self._prediction(1)
        if lv is None:
            return None
        if out is None:
            out = np.empty(lv.shape[0], np.float32)
        np.multiply(lv, 0.5, out=out)
        np.exp(out, out=out)
        out *= self._batch.scorer.std
        return out

    def _prediction(self, which: int) -> np.ndarray | None:
        """Normalised pred_mu (0) or pred_lv (1) of the next observation, None if there is none."""
        b = self._batch
        if not b.scorer.dynamics:
            return None
        if self._fused is not None:
            mu, lv, has = self._fused.prediction()
        else:
            mu, lv, has = b.state.pred_mu[0], b.state.pred_lv[0], bool(b.state.has_pred[0])
        return (mu, lv)[which] if has else None

    def step(self, obs, action=None, timestamp: float | None = None,
             missing: np.ndarray | None = None) -> Verdict:  # fmt: skip
        """Score one observation (D,) with the action (A,) taken after it (dynamics objective).

        ``timestamp`` (seconds) is only used by the staleness check. ``missing`` (D,) bool, for
        a model trained with channel masking (:attr:`channel_mask`): channels whose value is a
        stand-in at this step, such as a sensor substituted by the monitor's own prediction; the
        model, told so, corrects them from the other channels (cross-channel reconstruction)
        instead of rolling the stand-in on.
        Both backends take it (the fused kernel sets the mask indicator among its inputs).
        """
        if missing is not None and not np.any(missing):
            missing = None
        if missing is not None and not self.channel_mask:
            return self._error_verdict(int(self._batch.state.t[0]), ConfigError(
                "missing channels need a model trained with channel masking (rapt train "
                "--channel-mask); this monitor's model reads every channel"))  # fmt: skip
        fused = self._fused is not None and (missing is None or self._fused.channel_mask)
        if fused:  # good input: one kernel call; anything else: checked path
            try:
                fast = self._fused.step(obs, action, missing)
            except Exception:  # noqa: BLE001 - nothing was committed: the checked step decides
                fast = None
            if fast is not None:
                return self._fast_verdict(fast, obs, timestamp)
        t = int(self._batch.state.t[0])
        try:
            v = self._batch.step(obs, None if action is None else action,
                                 missing=None if missing is None else np.asarray(missing, bool)[None])
            stale = None if self._guard is None else self._guard.step(obs, timestamp)
            if self._latency is not None:  # fed every step: its history must be whole
                stale = stale or self._late(obs)
        except Exception as exc:  # the control loop must never see an exception
            return self._error_verdict(t, exc)
        if stale is not None and v.reason[0] is None:
            v.reason[0], v.is_anomaly[0] = stale, True
        triggered: tuple[str, ...] = ()
        if v.is_anomaly[0] and not v.bad_input[0]:
            dims = fired_dims(self._batch.last_decision, v.scored)
            triggered = tuple(self.dim_names[i] for i in dims)
        return Verdict(
            t=t,
            is_anomaly=bool(v.is_anomaly[0]),
            risk=float(v.risk[0]),
            gates={"local": float(v.local[0]), "global": float(v.global_[0]),
                   "range": float(v.range_[0]), "cusum": float(v.cusum[0])},
            triggered=triggered,
            scores=v.scores[0],
            warmup=bool(v.warmup[0]),
            data_quality=v.reason[0],
            prediction=self.predict_next(),
        )

    def _late(self, obs) -> str | None:
        """The data-quality reason when this reading reveals observation latency, else None."""
        added = self._latency.observe(np.asarray(obs, np.float64).reshape(-1))
        if not added:
            return None
        return (f"replayed input: the readings are {self._latency.lag} step(s) late (observation "
                "latency: every sensor channel equals a reading received earlier)")  # fmt: skip

    def _error_verdict(self, t: int, exc: Exception) -> Verdict:
        return Verdict(
            t,
            True,
            float("inf"),
            {},
            (),
            np.zeros(len(self.dim_names), np.float32),
            data_quality=f"monitor error: {type(exc).__name__}: {exc}",
        )

    def _fast_verdict(self, fast: tuple, obs, timestamp: float | None) -> Verdict:
        """The verdict of a step scored by :func:`rapt.monitor.fused.fused_step`."""
        _, alarm, warm, t, local, glob, rng, cus, risk, n_fired = fast
        stale = None
        if self._guard is not None or self._latency is not None:
            try:
                stale = None if self._guard is None else self._guard.step(obs, timestamp)
                if self._latency is not None:
                    stale = stale or self._late(obs)
            except Exception as exc:  # the control loop must never see an exception
                return self._error_verdict(t, exc)
            alarm = alarm or stale is not None
        f = self._fused
        triggered: tuple[str, ...] = ()
        if alarm and n_fired:
            names = self.dim_names
            triggered = tuple([names[i] for i in f.fired[:n_fired].tolist()])
        gates = {"local": local, "global": glob, "range": rng, "cusum": cus}
        return Verdict(t, alarm, risk, gates, triggered, f.scores.copy(), warm, stale,
                       self.predict_next())


def _latency_detector(batch: BatchMonitor):
    """The replay detector of ``check_latency``, on the checkpoint's declared channel roles."""
    from rapt.monitor.latency import LatencyCompensator

    ckpt = getattr(batch.scorer, "ckpt", None)
    schema = getattr(ckpt, "channels", None)
    if schema is None:
        raise ConfigError("check_latency needs the channel roles (joint_pos, joint_vel, gyro, "
                          "gravity) in the checkpoint: train with --roles or --schema, or attach "
                          "them with 'rapt calibrate --schema'; an exported .onnx carries none")  # fmt: skip
    return LatencyCompensator(schema, ckpt.dt)
