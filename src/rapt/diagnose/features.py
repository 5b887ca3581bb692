"""A fixed-length feature vector from one evidence package, for the learned diagnosis.

Everything here is what a deployed monitor has at detection time: the gates and their timing, the
decision risk before and after the alarm, the saliency shares per declared role and body group,
the kinematic signatures of the most attributed channels, the physical consistency checks as
numbers (``rapt.explain.physical``) and the offline rubric's score per cause. Only these evidence
sections are read (:data:`READS`); ``ground_truth`` and ``context`` (the simulator's fall flags,
task and policy names) never are, and the tests enforce it.

A value that cannot be computed (a check that did not run, a role that is missing) is NaN, which
the gradient-boosted trees route on their own; ``checks_not_run`` counts those checks so the model
and the reader know the evidence was incomplete.

**Feature sets** (:data:`FEATURE_SETS`). ``v1`` is the set the shipped model was trained on, in its
order; :func:`evidence_features` returns it by default. ``monitor`` are the monitor-relative forms
of the score-derived features (:func:`monitor_relative`): the risk profile as a share of the
alarm's own peak, the fired gates relative to each other, and the fired dimensions' scores in
units of the monitor's own nominal tails (``evidence["monitor_scale"]``, the calibration's
per-dimension base, tail threshold and nominal quantiles and its global scale). ``v2`` is ``v1``
without the raw score magnitudes that move between monitors (:data:`MONITOR_SCALED`), plus the
``monitor`` features. Whatever set is asked for, the returned row also carries the others
(:attr:`FeatureRow.extra`), so a model trained on any set ranks from ``evidence_features``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

READS = (
    "detection", "episode", "saliency", "saliency_roles", "risk_profile", "concentration",
    "signatures", "checks", "monitor_scale",
)  # fmt: skip
"""The evidence sections features are computed from; nothing else is read."""

NEVER_READ = ("ground_truth", "context", "fault_params", "obs_clean", "fell", "fall_step")
"""Simulator-only or label fields that must not influence a feature."""

ROLES = ("joint_pos", "joint_vel", "gyro", "gravity", "orientation", "command", "last_action",
         "action_input", "other")  # fmt: skip
CHECKS = ("position_velocity", "imu", "tracking")
MONITOR_SCALED = ("det_peak_risk_log", "gate_local_max_log", "gate_global_risk_log",
                  "risk_before_mean", "risk_before_max", "risk_after_1s_mean", "risk_after_3s_mean",
                  "risk_after_3s_max")  # fmt: skip
"""``v1`` features that are raw risk magnitudes: how far the same fault takes the risk depends on
how sensitive a monitor is relative to its own nominal tails, so they move between monitors;
``v2`` replaces them by their monitor-relative forms (:func:`monitor_relative`)."""
RISK_KEYS = ("before_mean", "before_max", "rise_s", "after_1s_mean", "after_3s_mean",
             "after_3s_max", "after_3s_alarm", "peak_after_s", "log_after_s")  # fmt: skip
"""The keys of ``evidence["risk_profile"]`` (:func:`rapt.explain.evidence.risk_profile`)."""


def _f(x: Any) -> float:
    """A float, NaN for None / non-finite."""
    if x is None:
        return math.nan
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v if math.isfinite(v) else math.nan


def _log(x: Any) -> float:
    v = _f(x)
    return math.log(max(v, 1e-6)) if math.isfinite(v) else math.nan


def _top(values: list[float], k: int) -> list[float]:
    """The ``k`` largest values, largest first, NaN-padded."""
    v = sorted((x for x in values if math.isfinite(x)), reverse=True)[:k]
    return v + [math.nan] * (k - len(v))


def _detection(ev: dict[str, Any], out: dict[str, float]) -> None:
    det, ep = ev["detection"], ev.get("episode", {})
    gates = det.get("gates", {})
    out["det_time_s"] = _f(det.get("time_from_start_s"))
    out["det_peak_risk_log"] = _log(det.get("peak_risk"))
    out["det_persistence"] = _f(det.get("persistence"))
    out["gate_local_n"] = float(len(gates.get("local", [])))
    out["gate_local_max_log"] = _log(max([g["risk"] for g in gates.get("local", [])], default=None))
    out["gate_global"] = float(bool(gates.get("global")))
    out["gate_global_risk_log"] = _log(gates.get("global_risk"))
    out["gate_range_n"] = float(len(gates.get("range", [])))
    out["gate_accumulated"] = float(bool(gates.get("accumulated")))
    out["ep_dims"] = _f(ep.get("n_dims"))
    prof = ev.get("risk_profile") or {}
    for k in RISK_KEYS:
        v = _f(prof.get(k))
        out[f"risk_{k}"] = min(v, 8.0) if k == "log_after_s" else v


def _saliency(ev: dict[str, Any], out: dict[str, float]) -> None:
    sal = ev.get("saliency", {})
    out["sal_onset_before_s"] = _f(sal.get("onset_before_detection_s"))
    out["sal_rel_completeness_log"] = _log(sal.get("relative_completeness_error"))
    out["sal_concentration"] = _f(ev.get("concentration"))
    sr = ev.get("saliency_roles") or {}
    roles, onsets = sr.get("roles", {}), sr.get("onset_steps_before_end", {})
    for r in ROLES:
        out[f"sal_role_{r}"] = _f(roles.get(r, 0.0))
        out[f"sal_onset_{r}"] = _f(onsets.get(r))
    groups = sorted((sr.get("groups") or {}).values(), reverse=True)
    out["sal_group_top"] = groups[0] if groups else math.nan
    out["sal_group_second"] = groups[1] if len(groups) > 1 else math.nan
    dims = [_f(r.get("abs_total")) for r in sal.get("top_dimensions", [])]
    total = sum(x for x in dims if math.isfinite(x)) or math.nan
    out["sal_top1_of_top10"] = dims[0] / total if dims else math.nan
    out["sal_top3_of_top10"] = sum(dims[:3]) / total if dims else math.nan
    sig = ev.get("signatures", [])
    for key in ("frozen", "jump", "amplitude_ratio", "roughness_ratio", "saturation"):
        vals = [_f(s.get(key)) for s in sig]
        tr = _log if key in ("jump", "amplitude_ratio", "roughness_ratio") else _f
        out[f"sig1_{key}"] = tr(vals[0]) if vals else math.nan
        out[f"sig_max_{key}"] = tr(max(vals)) if vals else math.nan
    amps = [abs(_log(s.get("amplitude_ratio"))) for s in sig]
    out["sig_max_abs_log_amp"] = max(amps) if amps else math.nan


def _frozen_replayed(ck: dict[str, Any], out: dict[str, float]) -> None:
    frozen = ck.get("frozen") or []
    out["frozen_n"] = float(len(frozen))
    out["frozen_max_steps"] = float(max([r["steps"] for r in frozen], default=0))
    rep = ck.get("replayed") or {}
    out["replayed_steps"] = _f(rep.get("steps", 0))
    out["replayed_lag"] = _f(rep.get("lag", 0))


def _position_velocity(pv: dict[str, Any] | None, out: dict[str, float]) -> None:
    rows = (pv or {}).get("coordinates", [])
    ok = pv is not None
    noise = [_log(r["noise_ratio"]) for r in rows]
    jumps = [_f(r["jump"]) for r in rows]
    drift = [_f(r["drift"]) for r in rows]
    slope = [_log(r["slope_ratio"]) for r in rows if r.get("slope_ratio") is not None]
    out["pv_noise_median_log"] = _log(pv["noise_ratio"]) if ok else math.nan
    for i, v in enumerate(_top(noise, 3)):
        out[f"pv_noise_top{i + 1}_log"] = v
    for i, v in enumerate(_top(jumps, 3)):
        out[f"pv_jump_top{i + 1}"] = v
    if rows:
        k = int(np.nanargmax([j if math.isfinite(j) else -1 for j in jumps]))
        out["pv_jump_isolation"] = _f(rows[k]["isolation"])
        steps = [r["jump_step"] for r in rows if r.get("jump_step") is not None and r["jump"] > 3]
        out["pv_jump_same_step"] = float(max(np.bincount(steps).max(), 0)) if steps else 0.0
    else:
        out["pv_jump_isolation"] = out["pv_jump_same_step"] = math.nan
    out["pv_jumps_over3"] = float(sum(j > 3 for j in jumps)) if ok else math.nan
    out["pv_drift_max"] = max(drift) if drift else math.nan
    out["pv_drift_over5"] = float(sum(d > 5 for d in drift)) if ok else math.nan
    out["pv_slope_n"] = float(len(slope)) if ok else math.nan
    out["pv_slope_max_log"] = max(slope) if slope else math.nan
    out["pv_slope_min_log"] = min(slope) if slope else math.nan
    out["pv_slope_median_log"] = float(np.median(slope)) if slope else math.nan
    out["pv_slope_off_n"] = float(sum(abs(s) > math.log(1.3) for s in slope)) if ok else math.nan
    swap = (pv or {}).get("swap")
    out["pv_swap_size"] = _f(swap["size"]) if swap else (0.0 if ok else math.nan)


def _imu(imu: dict[str, Any] | None, out: dict[str, float]) -> None:
    for key in ("jump", "isolation", "gyro_peak", "gyro_gain", "noise_ratio", "gyro_corr"):
        out[f"imu_{key}_log"] = _log((imu or {}).get(key))
    out["imu_tilt_shift_deg"] = _f((imu or {}).get("tilt_shift_deg"))
    out["imu_gyro_offset"] = _f((imu or {}).get("gyro_offset"))


def _tracking(tr: dict[str, Any] | None, out: dict[str, float]) -> None:
    rows = (tr or {}).get("joints", [])
    ok = tr is not None
    ratio = [_log(r["ratio"]) for r in rows]
    for i, v in enumerate(_top(ratio, 4)):
        out[f"trk_ratio_top{i + 1}_log"] = v
    top = _top(ratio, 2)
    out["trk_ratio_gap_log"] = top[0] - top[1] if len(rows) > 1 else math.nan
    out["trk_ratio_median_log"] = float(np.median(ratio)) if ratio else math.nan
    for thr in (2, 5, 20):
        out[f"trk_over{thr}"] = float(sum(r > math.log(thr) for r in ratio)) if ok else math.nan
    offs = [abs(_f(r["offset"])) for r in rows]
    rad = [abs(_f(r["offset_rad"])) for r in rows]
    out["trk_offset_max"] = max(offs) if offs else math.nan
    out["trk_offset_rad_max"] = max(rad) if rad else math.nan
    lags = [_f(r["lag_change"]) for r in rows if _f(r["r2"]) >= 0.8]
    out["trk_lag_change"] = _f((tr or {}).get("lag_change"))
    out["trk_lag_change_mean"] = float(np.mean(lags)) if lags else math.nan
    out["trk_lag_change_pos_frac"] = float(np.mean([x > 0 for x in lags])) if lags else math.nan
    out["trk_early_log"] = _log((tr or {}).get("early"))
    out["trk_late_log"] = _log((tr or {}).get("late"))
    out["trk_late_over_early_log"] = out["trk_late_log"] - out["trk_early_log"]
    mir, com = (tr or {}).get("mirrored"), (tr or {}).get("common")
    out["trk_mirrored_rad"] = _f(mir["size_rad"]) if mir else (0.0 if ok else math.nan)
    out["trk_common_rad"] = _f(com["size_rad"]) if com else (0.0 if ok else math.nan)


def _ratio_log(a: Any, b: Any) -> float:
    """log(a / b), NaN unless both are positive and finite."""
    x, y = _f(a), _f(b)
    return math.log(x / y) if x > 0 and y > 0 else math.nan


def _tail_units(ms: dict[str, Any], name: str, risk: float) -> tuple[float, float]:
    """One fired dimension's local risk as (exceedance over its tail threshold, score in its
    nominal quantile range) from the monitor's calibration scale: ``(s - base) / (thr - base)``
    and ``(s - q50) / (qhi - q50)`` with ``s = base + risk * risk_scale * (thr - base)``."""
    try:
        j = ms["names"].index(name)
        base, thr, k = float(ms["local_base"][j]), float(ms["local_thr"][j]), float(ms["risk_scale"])
    except (KeyError, ValueError, TypeError, IndexError):
        return math.nan, math.nan
    tail = risk * k
    q50, qhi = ms.get("score_q50"), ms.get("score_qhi")
    if q50 is None or qhi is None or not float(qhi[j]) > float(q50[j]):
        return tail, math.nan
    score = base + tail * (thr - base)
    return tail, (score - float(q50[j])) / (float(qhi[j]) - float(q50[j]))


def monitor_relative(ev: dict[str, Any], out: dict[str, float]) -> None:
    """Score-derived features relative to the monitor that produced them (the ``monitor`` set).

    * ``m_risk_*_rel``: the risk profile before and after the alarm as a share of the episode's
      peak risk (a monitor twice as sensitive to this fault doubles both);
    * ``m_gate_*``: the fired local gates relative to each other and to the global gate (the top
      dimension's share of the fired local risk, log global over top local risk);
    * ``m_gate_local_tail_log`` / ``m_gate_local_z_log``: the top fired dimension's score in
      units of that dimension's own tail threshold (the per-hour operating point's global scale
      taken out) and of its nominal median-to-upper-quantile range, from
      ``evidence["monitor_scale"]`` (NaN for evidence built before it was stored);
    * ``m_global_z_log``: the mean score at the alarm over the calibration's nominal range of it;
    * ``m_sal_role_*``, ``m_sal_group_*``: the saliency shares of the observation channels only
      (a forward-dynamics monitor also attributes to its action inputs, a reconstruction
      monitor has none, which shrinks every other share).
    """
    det = ev.get("detection", {})
    gates = det.get("gates", {})
    prof = ev.get("risk_profile") or {}
    peak = _f(det.get("peak_risk"))
    for k in ("before_mean", "before_max", "after_1s_mean", "after_3s_mean", "after_3s_max"):
        v = _f(prof.get(k))
        out[f"m_risk_{k}_rel"] = v / peak if peak > 0 and math.isfinite(v) else math.nan
    local = [(g.get("name"), _f(g.get("risk"))) for g in gates.get("local", [])]
    local = [(n, r) for n, r in local if math.isfinite(r)]
    total = sum(r for _, r in local)
    out["m_gate_local_top_share"] = max(r for _, r in local) / total if total > 0 else math.nan
    top = max(local, key=lambda x: x[1]) if local else (None, math.nan)
    out["m_gate_global_over_local_log"] = _ratio_log(gates.get("global_risk"), top[1])
    sr = ev.get("saliency_roles") or {}
    roles = sr.get("roles") or {}
    obs_share = 1.0 - _f(roles.get("action_input", 0.0))
    for r in ROLES:
        if r != "action_input":
            v = _f(roles.get(r, 0.0))
            out[f"m_sal_role_{r}"] = v / obs_share if obs_share > 1e-9 else math.nan
    groups = sorted((v for k, v in (sr.get("groups") or {}).items() if k != "action_input"),
                    reverse=True)  # fmt: skip
    gsum = sum(groups)
    out["m_sal_group_top"] = groups[0] / gsum if gsum > 0 else math.nan
    out["m_sal_group_second"] = groups[1] / gsum if len(groups) > 1 and gsum > 0 else math.nan
    ms = ev.get("monitor_scale") or {}
    tail, z = _tail_units(ms, top[0], top[1]) if local and ms else (math.nan, math.nan)
    out["m_gate_local_tail_log"] = _log(tail) if tail > 0 else math.nan
    out["m_gate_local_z_log"] = _log(z) if z > 0 else math.nan
    g = math.nan
    try:
        gr, k = _f(gates.get("global_risk")), float(ms["risk_scale"])
        base, thr = float(ms["global_base"]), float(ms["global_thr"])
        q50, qhi = float(ms["global_q50"]), float(ms["global_qhi"])
        if qhi > q50:
            g = (base + gr * k * (thr - base) - q50) / (qhi - q50)
    except (KeyError, TypeError, ValueError):
        pass
    out["m_global_z_log"] = _log(g) if g > 0 else math.nan


def _rubric(ev: dict[str, Any], out: dict[str, float]) -> None:
    from rapt.diagnose.offline import offline_scores
    from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY

    scores = offline_scores({k: ev[k] for k in READS if k in ev})
    for c in DEFAULT_TAXONOMY:
        out[f"rubric_{c.key}"] = float(scores.get(c.key, (0.0, []))[0])


class FeatureRow(dict):
    """The features of one feature set, name -> value in the set's order, plus :attr:`extra`:
    the features of the other sets of the same evidence (so that a model names what it needs)."""

    extra: dict[str, float]

    def __init__(self, values: dict[str, float], extra: dict[str, float] | None = None):
        super().__init__(values)
        self.extra = dict(extra or {})

    def value(self, name: str) -> float:
        """The feature ``name`` from this set or another (NaN when no set has it)."""
        return self[name] if name in self else self.extra.get(name, math.nan)


FEATURE_SETS = ("v1", "monitor", "v2", "all")
"""``v1``: the original features (the shipped model's); ``monitor``: the monitor-relative forms
only; ``v2``: ``v1`` without :data:`MONITOR_SCALED` plus ``monitor``; ``all``: ``v1`` plus
``monitor``."""


def evidence_features(evidence: dict[str, Any], feature_set: str = "v1") -> FeatureRow:
    """Name -> value (NaN where not computable) of one evidence package, in a fixed order, for
    ``feature_set`` (:data:`FEATURE_SETS`); the other sets' features ride along in ``extra``.

    Reads only the sections in :data:`READS`."""
    if feature_set not in FEATURE_SETS:
        raise ValueError(f"feature set {feature_set!r}; known: {', '.join(FEATURE_SETS)}")
    v1 = _v1_features(evidence)
    ev = {k: evidence[k] for k in READS if k in evidence}
    mon: dict[str, float] = {}
    monitor_relative(ev, mon)
    sets = {
        "v1": v1,
        "monitor": mon,
        "v2": {**{k: v for k, v in v1.items() if k not in MONITOR_SCALED}, **mon},
        "all": {**v1, **mon},
    }
    chosen = sets[feature_set]
    return FeatureRow(chosen, {k: v for k, v in sets["all"].items() if k not in chosen})


def _v1_features(evidence: dict[str, Any]) -> dict[str, float]:
    ev = {k: evidence[k] for k in READS if k in evidence}
    ev.setdefault("checks", {})
    ev.setdefault("signatures", [])
    out: dict[str, float] = {}
    _detection(ev, out)
    _saliency(ev, out)
    ck = ev["checks"]
    not_run = (ck.get("roles") or {}).get("not_run", {})
    out["checks_not_run"] = float(len(not_run))
    out["checks_no_reference"] = float(ck.get("reference_steps") is None)
    _frozen_replayed(ck, out)
    _position_velocity(ck.get("position_velocity"), out)
    _imu(ck.get("imu"), out)
    _tracking(ck.get("tracking"), out)
    _rubric(ev, out)
    return out


def feature_matrix(evidences: list[dict[str, Any]],
                   feature_set: str = "v1") -> tuple[np.ndarray, list[str]]:  # fmt: skip
    """(N, F) float32 and the feature names of ``feature_set``, from evidence packages."""
    rows = [evidence_features(e, feature_set) for e in evidences]
    names = list(rows[0]) if rows else []
    return np.array([[r.get(n, math.nan) for n in names] for r in rows], np.float32), names
