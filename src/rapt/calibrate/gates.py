"""Calibrated gates and their continuous risks; the decision itself is :mod:`rapt.calibrate.rule`.

Three ways to set the operating point (``GateConfig.mode``):

* ``per_hour`` (default): a promised rate of false alarms per hour of nominal operation.
  Per-dimension and global NLL tails are fitted by peaks over threshold (generalised Pareto), each
  dimension's threshold put at the same per-step exceedance probability ``tail_p``; the common
  scale of the single-step gates and the CUSUM's decision interval are then set from tail fits to
  the block maxima of their streamed, k-of-n-persisted traces, so the number of dimensions, their
  correlation, the control rate and the persistence rule are all accounted for. Half of the budget
  goes to the single-step gates, half to the CUSUM (``cusum_share``). The achieved rate is measured
  on held-out nominal episodes and reported with its Poisson upper bound
  (:mod:`rapt.calibrate.per_hour`).
* ``envelope``: the paper's rule, per-dimension ``tau_max + k_local sigma`` and global
  ``tau_global + k_global sigma`` over the calibration steps (the benchmark's paper-faithful rows).
* ``target_far``: the envelope, with its risk scaled so that a target fraction of held-out nominal
  episodes alarms.

Range gate: the channel envelope declared in the checkpoint's :class:`rapt.channels.ChannelSchema`
(joint limits, command ranges) where one is declared; elsewhere the observed per-dimension
[min, max] widened by ``range_margin`` times the range (floored at ``range_min_width``).

Each gate's risk is 0 at the calibration median (or range centre) and 1.0 at its boundary.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal, get_args

import numpy as np

from rapt.calibrate.alarms import GATES
from rapt.calibrate.report import CalibrationReport, EpisodeFalseAlarms
from rapt.calibrate.rule import RuleParams, RuleState, decide
from rapt.calibrate.stats import binomial_upper_bound
from rapt.errors import ConfigError, DataError, NotFittedError

_STREAM_BATCH = 256
"""Episodes streamed together by :meth:`Calibration.stream`."""
Mode = Literal["per_hour", "envelope", "target_far"]
MODES = get_args(Mode)
"""The ways to set the operating point (module docstring)."""
RangeUndeclared = Literal["auto", "on", "off"]
DeclaredConflict = Literal["observe", "keep"]


def parse_persistence(text: str) -> tuple[int, int]:
    """``"K/N"`` (alarm when K of the last N steps are beyond the boundary) as ``(k, n)``."""
    try:
        k, n = (int(x) for x in str(text).split("/"))
    except ValueError:
        raise ConfigError(f"persistence {text!r}; write K/N, e.g. 3/5 (1/1 is off)") from None
    return k, n


@dataclass(frozen=True)
class GateConfig:
    """How thresholds are set from nominal data."""

    mode: Mode = "per_hour"
    """``per_hour``: thresholds from tail models for a target false-alarm rate per hour.
    ``envelope``: the paper's max + k sigma rule. ``target_far``: the envelope scaled so that a
    target fraction of held-out nominal episodes raises an alarm."""
    target_per_hour: float = 0.1
    """``per_hour`` mode: promised false alarms per hour of nominal operation."""
    use_cusum: bool = True
    """``per_hour`` mode: add the evidence-accumulation (CUSUM) gate for persistent small faults."""
    cusum_share: float = 0.5
    """Fraction of the per-hour budget given to the CUSUM (the rest to the single-step gates)."""
    cusum_drift: float = 0.5
    """CUSUM allowance above the nominal mean of each channel's capped risk, in its std."""
    cusum_floor: float = 0.5
    """Smallest per-channel CUSUM unit (a channel that never accumulates in calibration)."""
    tail_p: float = 1e-5
    """Per-step exceedance probability at which each dimension's tail threshold is placed before
    the common scale is fitted (equalises the dimensions)."""
    tail_quantile: float = 0.98
    """Quantile over which per-dimension excesses are fitted by the generalised Pareto model."""
    block_s: float = 5.0
    """Block length (s) of the block maxima whose tail sets the per-hour operating point."""
    event_gap_s: float = 1.0
    """Alarms closer than this (s) count as one alarm event in the reported rates."""
    k_local: float = 5.0
    """``envelope``/``target_far``: per-dimension margin in standard deviations above the maximum."""
    k_global: float = 3.0
    """``envelope``/``target_far``: global margin in standard deviations above the maximum."""
    use_local: bool = True
    """Per-dimension gates (the paper's max aggregation); off leaves only the global mean gate
    (and the range gate), the ablation's "global mean" aggregation."""
    use_range: bool = True
    """Include the range gate on raw observations (the paper's hybrid detector)."""
    range_margin: float = 0.1
    """Fraction of each observed range added on both sides (channels without a declared envelope)."""
    declared_margin: float = 0.1
    """Fraction of a declared envelope's width added on both sides (sensor noise, limit compliance)."""
    declared_conflict: DeclaredConflict = "observe"
    """A channel whose nominal calibration data passes its declared envelope (beyond
    ``declared_margin``): the robot description and the data disagree, e.g. a simulator that
    does not enforce a velocity limit. ``observe``: its bounds cover both the envelope and the
    data, and count as an observed range (its share of the budget, and in ``per_hour`` mode its
    check at a longer deployment); the report names the channel and what the data reached.
    ``keep``: the declared bounds stay, and the calibration's own nominal data alarms on them."""
    range_share: float = 0.2
    """``per_hour`` mode: fraction of the per-hour budget given to the observed-range gate."""
    range_undeclared: RangeUndeclared = "auto"
    """``per_hour`` mode: the range gate on channels without a declared envelope, whose bounds
    come from the observed values. ``auto``: kept on a channel only where bounds fitted on 1/11
    of the calibration episodes never cross on the other 10/11 (a deployment ten times longer
    than the calibration), off elsewhere and said so in the report; ``on``: always (unverified);
    ``off``: never (only declared envelopes)."""
    range_min_width: float = 0.05
    """Smallest observed range width in physical units (for dimensions constant in calibration)."""
    warmup_steps: int = 5
    """Steps after reset during which the model gates are masked (recurrent state warming up)."""
    persistence_k: int = 1
    """Alarm only when at least k of the last n steps are beyond the boundary (k-of-n)."""
    persistence_n: int = 1
    """Window of the k-of-n persistence rule (1: every step decides on its own)."""
    latch: bool = False
    """Once raised, the alarm stays until the monitor's ``clear()`` or ``reset()``."""
    target_far: float = 0.005
    """Episode-level false-alarm rate for ``target_far`` mode."""
    confidence: float = 0.95
    """Confidence level of the reported upper bounds on false-alarm rates."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"mode={self.mode!r}; choose one of {', '.join(MODES)}")
        if not 0.0 < self.target_far < 1.0:
            raise ConfigError(f"target_far={self.target_far}; must be in (0, 1), e.g. 0.005")
        if not (self.target_per_hour > 0 and math.isfinite(self.target_per_hour)):
            raise ConfigError(
                f"target_per_hour={self.target_per_hour}; give a positive rate, e.g. 0.1 "
                "(one false alarm in 10 hours)"
            )
        if not 0.0 < self.cusum_share < 1.0 or not 0.0 < self.range_share < 1.0 or \
                self.cusum_share + self.range_share >= 1.0:
            raise ConfigError(
                f"cusum_share={self.cusum_share}, range_share={self.range_share}; each in (0, 1) "
                "and together below 1 (the rest goes to the single-step model gates)"
            )
        if self.range_undeclared not in get_args(RangeUndeclared):
            *rest, last = get_args(RangeUndeclared)
            raise ConfigError(f"range_undeclared={self.range_undeclared!r}; choose "
                              f"{', '.join(rest)} or {last}")  # fmt: skip
        if self.declared_conflict not in get_args(DeclaredConflict):
            raise ConfigError(f"declared_conflict={self.declared_conflict!r}; choose observe or "
                              "keep")  # fmt: skip
        if self.declared_margin < 0:
            raise ConfigError(f"declared_margin={self.declared_margin}; must be >= 0")
        if not 0.0 < self.tail_p < 0.01:
            raise ConfigError(f"tail_p={self.tail_p}; must be in (0, 0.01), e.g. 1e-5")
        if not 0.5 <= self.tail_quantile < 1.0:
            raise ConfigError(f"tail_quantile={self.tail_quantile}; must be in [0.5, 1), e.g. 0.98")
        if self.block_s <= 0 or self.event_gap_s < 0 or self.cusum_drift < 0:
            raise ConfigError("block_s must be > 0, event_gap_s and cusum_drift >= 0")
        if self.k_local < 0 or self.k_global < 0 or self.range_margin < 0:
            raise ConfigError("k_local, k_global and range_margin must be >= 0")
        if self.warmup_steps < 0:
            raise ConfigError(f"warmup_steps={self.warmup_steps}; must be >= 0")
        if not 1 <= self.persistence_k <= self.persistence_n:
            raise ConfigError(
                f"persistence_k={self.persistence_k}, persistence_n={self.persistence_n}; "
                "need 1 <= k <= n (k=n=1 turns persistence off)"
            )

    @staticmethod
    def from_dict(d: dict[str, Any], where: str = "calibration config") -> GateConfig:
        """Build from a dict; unknown keys are refused (a typo must not pass silently)."""
        known = {f.name for f in fields(GateConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown gate settings {unknown}; known: {sorted(known)}")
        return GateConfig(**d)


def updated_config(base: GateConfig | None, **given: Any) -> tuple[GateConfig, list[str]]:
    """``base`` (None: the defaults) with only the settings given (not None) replaced.

    A recalibration never resets a setting chosen earlier (range off, persistence, ...). Returns
    the config and the names of the settings changed.
    """
    base = base if base is not None else GateConfig()
    known = {f.name for f in fields(base)}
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


@dataclass
class Calibration:
    """Fitted thresholds. Arrays are (D,) float64; JSON-serialisable via :meth:`to_dict`."""

    config: GateConfig
    dim_names: list[str]
    local_thr: np.ndarray
    local_base: np.ndarray
    global_thr: float
    global_base: float
    range_lo: np.ndarray
    range_hi: np.ndarray
    risk_scale: float = 1.0
    """Scale of the model gates' risk (``per_hour`` and ``target_far`` modes)."""
    report: CalibrationReport = field(default_factory=CalibrationReport)
    """What the fit found (:class:`rapt.calibrate.report.CalibrationReport`)."""
    staleness: dict[str, Any] | None = None
    """Longest nominal unchanged run per channel (:class:`rapt.monitor.staleness.StalenessGuard`)."""
    range_scale: float | None = None
    """Scale of the range gate's risk; None: the model gates' ``risk_scale`` (envelope modes).
    ``per_hour`` calibrations set 1: a declared envelope is a physical limit."""
    cusum_ref: np.ndarray | None = None
    """(D+1,) CUSUM allowance per channel and for the global channel; None: no CUSUM gate."""
    cusum_h: np.ndarray | float = math.inf
    """(D+1,) CUSUM decision interval per channel, global last (inf: no CUSUM gate)."""

    def __post_init__(self) -> None:
        if not isinstance(self.report, CalibrationReport):  # the flat dict of calibration.json
            self.report = CalibrationReport.from_dict(self.report)

    # ------------------------------------------------------------------ the rule's parameters
    def rule(self) -> RuleParams:
        """The flat parameters every runtime's decision rule reads (scales folded in)."""
        cfg = self.config
        inf = np.full(len(self.dim_names), np.inf)
        den = np.maximum(self.local_thr - self.local_base, 1e-12) * self.risk_scale
        rscale = self.risk_scale if self.range_scale is None else self.range_scale
        half = 0.5 * (self.range_hi - self.range_lo) * rscale
        d = len(self.dim_names)
        h = np.broadcast_to(np.asarray(self.cusum_h, np.float64), (d + 1,)).copy()
        use_cusum = self.cusum_ref is not None and bool(np.isfinite(h).all())
        return RuleParams(
            local_base=np.asarray(self.local_base, np.float64),
            local_den=np.asarray(den if cfg.use_local else inf, np.float64),
            global_base=float(self.global_base),
            global_den=float(max(self.global_thr - self.global_base, 1e-12) * self.risk_scale),
            range_centre=0.5 * (self.range_hi + self.range_lo),
            range_half=np.asarray(half if cfg.use_range else inf, np.float64),
            cusum_ref=np.asarray(self.cusum_ref if use_cusum else np.zeros(len(inf) + 1), np.float64),
            cusum_h=h if use_cusum else np.full(d + 1, np.inf),
            warmup=int(cfg.warmup_steps),
            k=int(cfg.persistence_k),
            n=int(cfg.persistence_n),
            latch=bool(cfg.latch),
        )

    def risks(self, scores: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Single-step risks: per-dimension local (..., D), global (...), per-dimension range (..., D)."""
        p = self.rule()
        local = (scores - p.local_base) / p.local_den
        glob = (scores.mean(axis=-1) - p.global_base) / p.global_den
        rng = np.abs(obs - p.range_centre) / p.range_half
        return local, glob, rng

    def stream(self, traces: list[Trace], latch: bool = False,
               cusum_sums: bool = False) -> list[dict[str, np.ndarray]]:
        """Run the streaming rule over whole episodes, as the monitor would from a reset.

        Returns one dict per episode with (T,) arrays ``risk`` (after persistence) and the
        per-gate ``local``, ``global``, ``range``, ``cusum``. All episodes step together (padded),
        so this costs T vectorised steps, not T x episodes. ``latch`` False (default) reports the
        unlatched risk, from which alarm events are counted. ``cusum_sums`` adds the raw CUSUM
        sums per channel, ``cusum_sums`` (T, D+1).
        """
        if not traces:
            return []
        if len(traces) > _STREAM_BATCH:  # bounded memory: (batch, T, D) float64 at a time
            return [r for i in range(0, len(traces), _STREAM_BATCH)
                    for r in self.stream(traces[i : i + _STREAM_BATCH], latch, cusum_sums)]  # fmt: skip
        p = self.rule()
        if not latch and p.latch:
            p = replace(p, latch=False)
        n_ep, d = len(traces), p.dim
        lengths = np.array([t[0].shape[0] for t in traces])
        t_max = int(lengths.max())
        sc = np.zeros((n_ep, t_max, d))
        ob = np.tile(p.range_centre, (n_ep, t_max, 1))
        va = np.zeros((n_ep, t_max), bool)
        for i, (s, o, v) in enumerate(traces):
            sc[i, : len(s)], ob[i, : len(o)], va[i, : len(v)] = s, o, v
        va[:, : p.warmup] = False
        state = RuleState.zeros(n_ep, p)
        out = {k: np.zeros((n_ep, t_max)) for k in ("risk", *GATES)}
        if cusum_sums:
            out["cusum_sums"] = np.zeros((n_ep, t_max, d + 1))
        bad = np.zeros(n_ep, bool)
        for t in range(t_max):
            dec = decide(p, state, sc[:, t], ob[:, t], va[:, t], bad, np.full(n_ep, t))
            out["risk"][:, t], out["local"][:, t], out["global"][:, t] = dec.risk, dec.local, dec.global_
            out["range"][:, t], out["cusum"][:, t] = dec.range_, dec.cusum
            if cusum_sums:
                out["cusum_sums"][:, t] = state.cusum
        return [{k: v[i, : lengths[i]] for k, v in out.items()} for i in range(n_ep)]

    def episode_risk(self, scores: np.ndarray, obs: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """The streaming monitor's risk per step (T,) of one episode run from a reset.

        The episode alarms exactly where this exceeds 1.0 (latching only keeps it raised).
        """
        return self.stream([(scores, obs, np.asarray(valid, bool))])[0]["risk"]

    def to_dict(self) -> dict[str, Any]:
        return {
            "config": asdict(self.config),
            "dim_names": self.dim_names,
            "local_thr": self.local_thr.tolist(),
            "local_base": self.local_base.tolist(),
            "global_thr": self.global_thr,
            "global_base": self.global_base,
            "range_lo": self.range_lo.tolist(),
            "range_hi": self.range_hi.tolist(),
            "risk_scale": self.risk_scale,
            "range_scale": self.range_scale,
            "cusum_ref": None if self.cusum_ref is None else self.cusum_ref.tolist(),
            "cusum_h": (np.asarray(self.cusum_h, float).tolist()
                        if np.isfinite(np.asarray(self.cusum_h, float)).all() else None),
            "report": self.report.to_dict(),
            "staleness": self.staleness,
        }

    @staticmethod
    def from_dict(d: Calibration | Mapping[str, Any] | None,
                  where: str = "calibration.json") -> Calibration:  # fmt: skip
        """Rebuild from :meth:`to_dict`'s output (older files without the newer keys load too);
        a :class:`Calibration` is returned as it is."""
        if isinstance(d, Calibration):
            return d
        if d is None:
            raise NotFittedError(f"{where}: the checkpoint is not calibrated; run 'rapt calibrate'")
        if not isinstance(d, Mapping):
            raise ConfigError(f"{where}: expected a JSON object, got {type(d).__name__}; "
                              "re-run 'rapt calibrate'")  # fmt: skip
        known = {f.name for f in fields(Calibration)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown keys {unknown}; re-run 'rapt calibrate'")
        arr = lambda k: np.asarray(d[k], dtype=np.float64)  # noqa: E731
        try:
            return Calibration(
                config=GateConfig.from_dict(d["config"], where=f"{where}: config"),
                dim_names=list(d["dim_names"]),
                local_thr=arr("local_thr"),
                local_base=arr("local_base"),
                global_thr=float(d["global_thr"]),
                global_base=float(d["global_base"]),
                range_lo=arr("range_lo"),
                range_hi=arr("range_hi"),
                risk_scale=float(d.get("risk_scale", 1.0)),
                report=CalibrationReport.from_dict(d.get("report") or {}),
                staleness=d.get("staleness"),
                range_scale=None if d.get("range_scale") is None else float(d["range_scale"]),
                cusum_ref=None if d.get("cusum_ref") is None else arr("cusum_ref"),
                cusum_h=math.inf if d.get("cusum_h") is None else arr("cusum_h"),
            )
        except KeyError as exc:
            raise ConfigError(f"{where}: missing key {exc}; re-run 'rapt calibrate'") from exc
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: malformed calibration ({exc}); re-run 'rapt calibrate'") from exc


def persistent(risk: np.ndarray, k: int, n: int) -> np.ndarray:
    """k-th largest risk over the trailing n steps (T,): above 1.0 iff k of the last n are."""
    if n == 1:
        return risk
    padded = np.concatenate([np.full(n - 1, -np.inf), risk])
    windows = np.lib.stride_tricks.sliding_window_view(padded, n)
    return np.partition(windows, n - k, axis=1)[:, n - k]


Trace = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(scores (T, D), obs (T, D), valid (T,) bool) of one scored episode."""


def _scored_steps(traces: list[Trace], warmup: int) -> tuple[np.ndarray, np.ndarray]:
    s, o = [], []
    for scores, obs, valid in traces:
        keep = valid.copy()
        keep[:warmup] = False
        s.append(scores[keep])
        o.append(obs)
    s_all = np.concatenate(s).astype(np.float64)
    if s_all.shape[0] < 2:
        raise DataError(
            f"calibration has {s_all.shape[0]} scored steps after {warmup} warm-up steps; "
            "give longer or more nominal episodes"
        )
    return s_all, np.concatenate(o).astype(np.float64)


def range_bounds(
    obs: np.ndarray,
    range_margin: float = 0.1,
    range_min_width: float = 0.05,
    envelope: tuple[np.ndarray, np.ndarray] | None = None,
    declared_margin: float = 0.1,
    conflict: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Range-gate bounds (lo, hi), each (D,) float64.

    Where ``envelope`` (declared (lo, hi), NaN where undeclared) gives a limit, it is widened by
    ``declared_margin`` times its width on each side: a measured joint angle passes its limit by
    the sensor noise and the limit's compliance, which is no fault. Elsewhere, from nominal raw
    observations (N, D): the per-dimension [min, max] widened by ``range_margin`` times the range
    on each side, the range first floored at ``range_min_width`` (physical units) so a dimension
    that was constant during calibration does not alarm on tiny changes. On ``conflict``
    channels (declared, but passed by the nominal data: :func:`declared_conflicts`) the bounds
    cover both.
    """
    obs = np.asarray(obs, dtype=np.float64)
    lo, hi = obs.min(axis=0), obs.max(axis=0)
    width = np.maximum(hi - lo, range_min_width)
    centre = 0.5 * (hi + lo)
    half = 0.5 * width * (1.0 + 2.0 * range_margin)
    lo, hi = centre - half, centre + half
    if envelope is not None:
        d_lo, d_hi = _padded(envelope, declared_margin)
        declared = np.isfinite(d_lo) & np.isfinite(d_hi)
        both = declared & (np.zeros(len(lo), bool) if conflict is None else conflict)
        lo = np.where(both, np.minimum(lo, d_lo), np.where(declared, d_lo, lo))
        hi = np.where(both, np.maximum(hi, d_hi), np.where(declared, d_hi, hi))
    return lo, hi


def _padded(envelope: tuple[np.ndarray, np.ndarray],
            declared_margin: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The declared envelope widened by ``declared_margin`` of its width on each side."""
    d_lo, d_hi = (np.asarray(e, np.float64) for e in envelope)
    declared = np.isfinite(d_lo) & np.isfinite(d_hi)
    pad = declared_margin * np.where(declared, d_hi - d_lo, 0.0)
    return d_lo - pad, d_hi + pad


def declared_mask(envelope: tuple[np.ndarray, np.ndarray] | None, d: int) -> np.ndarray:
    """(D,) bool: the channels whose range bounds come from a declared envelope."""
    if envelope is None:
        return np.zeros(d, bool)
    return np.isfinite(np.asarray(envelope[0], float)) & np.isfinite(np.asarray(envelope[1], float))


def declared_conflicts(obs: np.ndarray, envelope: tuple[np.ndarray, np.ndarray] | None,
                       declared_margin: float) -> np.ndarray:  # fmt: skip
    """(D,) bool: declared channels whose nominal values ``obs`` (N, D) pass the envelope widened
    by ``declared_margin``."""
    obs = np.asarray(obs, np.float64)
    if envelope is None or obs.size == 0:
        return np.zeros(obs.shape[-1], bool)
    d_lo, d_hi = _padded(envelope, declared_margin)
    declared = declared_mask(envelope, obs.shape[1])
    with np.errstate(invalid="ignore"):
        out = (obs.min(axis=0) < d_lo) | (obs.max(axis=0) > d_hi)
    return declared & out


def conflict_report(obs: np.ndarray, envelope: tuple[np.ndarray, np.ndarray],
                    conflict: np.ndarray, dim_names: list[str]) -> list[dict[str, Any]]:  # fmt: skip
    """Per conflicting channel: its declared limits and the range the nominal data reached."""
    obs = np.asarray(obs, np.float64)
    d_lo, d_hi = (np.asarray(e, np.float64) for e in envelope)
    return [{"channel": dim_names[i], "declared": [float(d_lo[i]), float(d_hi[i])],
             "seen": [float(obs[:, i].min()), float(obs[:, i].max())]}
            for i in np.flatnonzero(conflict)]  # fmt: skip


def envelope_conflicts(
    obs: np.ndarray, envelope: tuple[np.ndarray, np.ndarray] | None, cfg: GateConfig,
    dim_names: list[str], mirror: np.ndarray | None = None,
) -> tuple[np.ndarray, list[dict[str, Any]], tuple[np.ndarray, np.ndarray] | None]:  # fmt: skip
    """The declared channels the nominal ``obs`` pass: the (D,) mask whose bounds are to cover
    the data too (empty with ``declared_conflict="keep"``), the report's list of every one, and
    the envelope the bounds are to cover.

    ``mirror`` ((D,) int, :meth:`rapt.channels.ChannelSchema.mirrors`): a conflict on one side of
    the robot extends to the same channel on the other side, whose own calibration data may not
    have reached the limit yet. Its envelope is widened, at both ends, by as much of its width as
    the passing side went beyond its own (the report marks it ``mirror_of``)."""
    passed = declared_conflicts(obs, envelope, cfg.declared_margin)
    report = conflict_report(obs, envelope, passed, dim_names) if passed.any() else []
    if mirror is not None and passed.any() and cfg.declared_conflict == "observe":
        partner = np.asarray(mirror, np.int64)
        d_lo, d_hi = (np.array(e, np.float64) for e in envelope)
        width = d_hi - d_lo
        seen_lo, seen_hi = np.asarray(obs, np.float64).min(axis=0), np.asarray(obs, np.float64).max(axis=0)
        extra, declared = np.zeros_like(passed), declared_mask(envelope, len(passed))
        for i in np.flatnonzero(passed):
            j = int(partner[i])
            if j < 0 or passed[j] or not declared[j]:
                continue
            over = max(seen_hi[i] - d_hi[i], d_lo[i] - seen_lo[i], 0.0) / width[i]
            d_lo[j], d_hi[j] = d_lo[j] - over * width[j], d_hi[j] + over * width[j]
            extra[j] = True
            own = conflict_report(obs, envelope, np.arange(len(extra)) == j, dim_names)[0]
            report.append({**own, "mirror_of": dim_names[i],
                           "covered": [float(d_lo[j]), float(d_hi[j])]})  # fmt: skip
        envelope = (d_lo, d_hi)
        passed = passed | extra
    return (passed if cfg.declared_conflict == "observe" else np.zeros_like(passed)), report, envelope


def conflict_note(conflicts: list[dict[str, Any]], cfg: GateConfig) -> str | None:
    """The report's sentence on channels where the nominal data passed the declared envelope."""
    if not conflicts:
        return None
    mirrored = [c for c in conflicts if c.get("mirror_of")]
    own = [c for c in conflicts if not c.get("mirror_of")]
    c = own[0] if own else conflicts[0]
    eg = (f"{c['channel']} reached {c['seen'][0]:.3g}..{c['seen'][1]:.3g} against the declared "
          f"{c['declared'][0]:.3g}..{c['declared'][1]:.3g}")
    then = ("their bounds cover both and count as observed ranges"
            if cfg.declared_conflict == "observe" else
            "the declared bounds stay (declared_conflict='keep'), so nominal operation alarms")
    also = (f"; so do their {len(mirrored)} mirror channel(s) on the other side (e.g. "
            f"{mirrored[0]['channel']}, mirror of {mirrored[0]['mirror_of']})" if mirrored else "")
    return (f"nominal calibration data passes the declared envelope on {len(own)} "
            f"channel(s) (e.g. {eg}): {then}{also}. The robot description and the data disagree: "
            "check the limits (--urdf, --schema), or a simulator that does not enforce them")


def fit_calibration(
    traces: list[Trace],
    dim_names: list[str],
    config: GateConfig | None = None,
    holdout: list[Trace] | None = None,
    envelope: tuple[np.ndarray, np.ndarray] | None = None,
    dt: float = 0.02,
    exogenous: np.ndarray | None = None,
    mirror: np.ndarray | None = None,
) -> Calibration:
    """Fit thresholds on nominal ``traces``; ``holdout`` episodes choose (target-FAR) or check
    (per-hour) the operating point.

    Args:
        envelope: declared channel limits (lo, hi), NaN where undeclared
            (:meth:`rapt.channels.ChannelSchema.envelope`); None: observed ranges everywhere.
        dt: control period (s), for per-hour rates.
        exogenous: (D,) bool, channels set from outside the dynamics (commands): ``per_hour``
            mode keeps them out of the local and CUSUM gates (a command change is not
            predictable, and not a fault); the range gate still watches them.
        mirror: (D,) int, each sided channel's counterpart on the other side, -1 none
            (:meth:`rapt.channels.ChannelSchema.mirrors`): a declared envelope that nominal
            data passes on one side is treated as passed on both (:func:`envelope_conflicts`).
    """
    cfg = config or GateConfig()
    if not traces:
        raise DataError("calibration needs at least one nominal episode")
    if cfg.mode == "per_hour":
        from rapt.calibrate.per_hour import fit_per_hour

        return fit_per_hour(traces, dim_names, cfg, holdout=holdout, envelope=envelope, dt=dt,
                            exogenous=exogenous, mirror=mirror)  # fmt: skip
    scores, obs = _scored_steps(traces, cfg.warmup_steps)
    tau, sigma = scores.max(axis=0), scores.std(axis=0)
    base = np.median(scores, axis=0)
    mean = scores.mean(axis=1)
    g_tau, g_sigma, g_base = float(mean.max()), float(mean.std()), float(np.median(mean))
    eps = 1e-6
    conflict, conflicts, envelope = envelope_conflicts(obs, envelope, cfg, list(dim_names), mirror)
    range_lo, range_hi = range_bounds(obs, cfg.range_margin, cfg.range_min_width, envelope,
                                      cfg.declared_margin, conflict)  # fmt: skip
    calib = Calibration(
        config=cfg,
        dim_names=list(dim_names),
        local_thr=np.maximum(tau + cfg.k_local * sigma, base + eps),
        local_base=base,
        global_thr=max(g_tau + cfg.k_global * g_sigma, g_base + eps),
        global_base=g_base,
        range_lo=range_lo,
        range_hi=range_hi,
    )
    calib.report = CalibrationReport(mode=cfg.mode, n_episodes=len(traces),
                                     n_steps=int(scores.shape[0]), fit={
        "tau_max": tau.tolist(),
        "sigma": sigma.tolist(),
        "tau_global": g_tau,
        "sigma_global": g_sigma,
        "range_declared": int((declared_mask(envelope, len(dim_names)) & ~conflict).sum()),
        "range_conflicts": conflicts,
    }, notes=tuple(n for n in [conflict_note(conflicts, cfg)] if n))  # fmt: skip
    if cfg.mode == "target_far":
        pool = holdout if holdout else traces
        peaks = np.sort([r["risk"].max() for r in calib.stream(pool)])[::-1]
        n = len(peaks)
        allowed = int(np.floor(cfg.target_far * n))
        scale = float(max(peaks[min(allowed, n - 1)], 1e-6))
        calib.risk_scale = scale
        alarms = int((peaks / scale > 1.0).sum())
        calib.report = _far_report(calib.report, alarms, n, cfg, holdout_given=bool(holdout))
    return calib


def _far_report(rep: CalibrationReport, alarms: int, n: int, cfg: GateConfig,
                holdout_given: bool) -> CalibrationReport:  # fmt: skip
    far = EpisodeFalseAlarms(cfg.target_far, n, alarms,
                             binomial_upper_bound(alarms, n, cfg.confidence), cfg.confidence,
                             "holdout" if holdout_given else "calibration (optimistic)")  # fmt: skip
    needed = int(np.ceil(np.log(1 - cfg.confidence) / np.log(1 - cfg.target_far)))
    warning = None
    if n < needed:
        warning = (
            f"{n} held-out nominal episodes cannot show a false-alarm rate of {cfg.target_far:g} "
            f"at {cfg.confidence:.0%} confidence; that needs at least {needed} episodes"
        )
    return rep.with_(far=far, warning=warning or rep.warning)
