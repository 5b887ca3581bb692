"""The decision rule, defined once: gate risks, CUSUM evidence, k-of-n persistence, latching.

Every runtime evaluates the same rule on its own arrays:

* the numpy :class:`rapt.monitor.BatchMonitor` and the offline
  :meth:`rapt.calibrate.gates.Calibration.episode_risk` call :func:`decide` with numpy arrays;
* :class:`rapt.monitor.torch_batch.TorchBatchMonitor` calls it with torch tensors;
* the fused numba kernel runs a scalar transcription of :func:`decide`
  (:func:`rapt.monitor.fused.rule.decide`), reading the same :class:`RuleParams`;
  ``tests/monitor/test_rule_parity.py`` checks it against the numpy monitor over streamed
  rollouts, and ``tests/monitor/test_monitor.py`` the torch batch monitor.

A new gate is added here (and transcribed into the kernel); nothing else decides.

Per stream and step, with every scale already folded into the parameters::

    local_i  = (score_i - local_base_i) / local_den_i            (valid steps, else 0)
    global   = (mean_i score_i - global_base) / global_den        (valid steps, else 0)
    range_i  = |obs_i - range_centre_i| / range_half_i           (always; 0 when off)
    c_i     <- max(0, c_i + min(local_i, 1) - cusum_ref_i)       (valid steps; i = 0..D-1)
    c_D     <- max(0, c_D + min(global, 1) - cusum_ref_D)        (the global channel)
    cusum    = max_i c_i / cusum_h_i                              (0 when off)
    risk     = max(max_i local_i, global, max_i range_i, cusum)
    risk     = k-th largest risk of the last n steps              (k-of-n persistence)
    alarm    = risk > 1  or  bad input  or  latched

Each gate's risk is 1.0 at its decision boundary. The CUSUM (Page's one-sided test) accumulates
evidence of a persistent small excess that no single step shows; its increments are capped at the
single-step boundary so one spike (the single-step gates' job) cannot fill it.

The array-library differences this needs (``max``/``amax``, ``sort``) are three small functions
below rather than a dependency on an array-API compatibility layer for the deploy runtime.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class RuleParams:
    """The decision rule's parameters, every array (D,) float64 (``cusum_ref`` (D+1,))."""

    local_base: np.ndarray
    local_den: np.ndarray
    """Local threshold minus base, times the model-gate scale (inf: local gates off)."""
    global_base: float
    global_den: float
    range_centre: np.ndarray
    range_half: np.ndarray
    """Half-width of the range gate's interval, times its scale (inf: range gate off)."""
    cusum_ref: np.ndarray
    """(D+1,) the CUSUM's reference (allowance) per channel, then for the global channel."""
    cusum_h: np.ndarray
    """(D+1,) the CUSUM decision interval per channel, global last (inf: CUSUM off)."""
    warmup: int
    k: int
    n: int
    latch: bool

    @property
    def use_cusum(self) -> bool:
        return bool(np.isfinite(np.asarray(self.cusum_h, dtype=float)).all())

    @property
    def dim(self) -> int:
        return int(self.local_base.shape[0])


# ------------------------------------------------------------------ array-library shims
def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def _amax(x, axis: int):
    return x.amax(dim=axis) if _is_torch(x) else x.max(axis=axis)


def _sort(x, axis: int):
    return x.sort(dim=axis).values if _is_torch(x) else np.sort(x, axis=axis)


def _mean(x, axis: int):
    return x.mean(dim=axis) if _is_torch(x) else x.mean(axis=axis)


@dataclass
class RuleState:
    """Per-stream state of the rule (N streams): the persistence ring, latch and CUSUM sums.

    ``ring[i, t % n]`` holds stream i's risk t steps after its reset (-inf: no step yet)::

        ring  (N, n)    float   risks of the last n steps, written at t % n
        latched (N,)    bool
        cusum (N, D+1)  float   CUSUM sums per channel, global last
    """

    ring: Any
    latched: Any
    cusum: Any

    @staticmethod
    def zeros(n_streams: int, params: RuleParams) -> RuleState:
        return RuleState(
            ring=np.full((n_streams, params.n), -np.inf),
            latched=np.zeros(n_streams, bool),
            cusum=np.zeros((n_streams, params.dim + 1)),
        )

    def reset(self, sel) -> None:
        self.ring[sel] = -np.inf
        self.latched[sel] = False
        self.cusum[sel] = 0.0


@dataclass
class Decision:
    """One step's decision for N streams."""

    alarm: Any  # (N,) bool
    risk: Any  # (N,) after persistence; inf for bad input
    local: Any  # (N,) largest local risk (0 on unscored steps)
    global_: Any  # (N,)
    range_: Any  # (N,) largest range risk
    cusum: Any  # (N,) largest CUSUM risk
    local_dims: Any  # (N, D) per-dimension local risk (unmasked)
    range_dims: Any  # (N, D)
    cusum_dims: Any  # (N, D) per-dimension CUSUM risk


def decide(p: RuleParams, state: RuleState, scores, obs, valid, bad, t_before) -> Decision:
    """Apply the rule to one step of N streams and update ``state`` in place.

    Args:
        scores: (N, D) per-dimension NLL; obs: (N, D) raw observation (physical units);
        valid: (N,) bool, the model gates count (scored, after warm-up, input good);
        bad: (N,) bool, the input could not be scored (flagged, never nominal);
        t_before: (N,) int, steps since reset before this one (the ring slot).
    """
    torch_like = _is_torch(scores)
    where = _where(torch_like)
    zeros_like = _zeros_like(torch_like)
    valid = valid & ~bad
    local = (scores - p.local_base) / p.local_den
    glob = (_mean(scores, -1) - p.global_base) / p.global_den
    rng = abs(obs - p.range_centre) / p.range_half
    rng = where(bad[:, None], zeros_like(rng), rng)
    zero = zeros_like(glob)
    l_max = where(valid, _amax(local, 1), zero)
    g = where(valid, glob, zero)
    r_max = _amax(rng, 1)
    risk = _maximum(_maximum(l_max, g), r_max)
    c_dims = zeros_like(local)
    c_max = zero
    if p.use_cusum:
        inc_l = _minimum(local, 1.0) - p.cusum_ref[:-1]
        inc_g = _minimum(glob, 1.0) - p.cusum_ref[-1]
        cl = _maximum(state.cusum[:, :-1] + inc_l, zeros_like(inc_l))
        cg = _maximum(state.cusum[:, -1] + inc_g, zero)
        state.cusum[:, :-1] = where(valid[:, None], cl, state.cusum[:, :-1])
        state.cusum[:, -1] = where(valid, cg, state.cusum[:, -1])
        c_dims = state.cusum[:, :-1] / p.cusum_h[:-1]
        c_max = _maximum(_amax(c_dims, 1), state.cusum[:, -1] / p.cusum_h[-1])
        risk = _maximum(risk, c_max)
    if p.n > 1:  # k-of-n persistence: the k-th largest risk of the last n steps
        n_rows = risk.shape[0]
        rows = _arange(torch_like, n_rows, risk)
        state.ring[rows, t_before % p.n] = where(bad, -np.inf + zero, risk)
        risk = _sort(state.ring, 1)[:, p.n - p.k]
    inf = np.inf + zero
    risk = where(bad | (risk != risk), inf, risk)
    alarm = (risk > 1.0) | bad | state.latched
    if p.latch:
        state.latched |= alarm
    return Decision(alarm, risk, l_max, g, r_max, c_max, local, rng, c_dims)


def fired_dims(d: Decision, valid, row: int = 0) -> np.ndarray:
    """Indices of the dimensions whose local, range or CUSUM gate is beyond its boundary."""
    fired = (np.asarray(d.range_dims[row]) > 1.0) | (np.asarray(d.cusum_dims[row]) > 1.0)
    if bool(np.asarray(valid)[row]):
        fired |= np.asarray(d.local_dims[row]) > 1.0
    return np.flatnonzero(fired)


def _where(torch_like: bool):
    if torch_like:
        import torch

        def w(c, a, b):
            return torch.where(c, torch.as_tensor(a, dtype=b.dtype, device=b.device) if not
                               isinstance(a, torch.Tensor) else a, b)  # fmt: skip

        return w
    return np.where


def _zeros_like(torch_like: bool):
    if torch_like:
        import torch

        return torch.zeros_like
    return np.zeros_like


def _maximum(a, b):
    if _is_torch(a) or _is_torch(b):
        import torch

        return torch.maximum(a, b)
    return np.maximum(a, b)


def _minimum(a, cap: float):
    if _is_torch(a):
        return a.clamp(max=cap)
    return np.minimum(a, cap)


def _arange(torch_like: bool, n: int, like):
    if torch_like:
        import torch

        return torch.arange(n, device=like.device)
    return np.arange(n)


__all__ = ["Decision", "RuleParams", "RuleState", "decide", "fired_dims"]
