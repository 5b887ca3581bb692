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
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

READS = (
    "detection", "episode", "saliency", "saliency_roles", "risk_profile", "concentration",
    "signatures", "checks",
)  # fmt: skip
"""The evidence sections features are computed from; nothing else is read."""

NEVER_READ = ("ground_truth", "context", "fault_params", "obs_clean", "fell", "fall_step")
"""Simulator-only or label fields that must not influence a feature."""

ROLES = ("joint_pos", "joint_vel", "gyro", "gravity", "orientation", "command", "last_action",
         "action_input", "other")  # fmt: skip
CHECKS = ("position_velocity", "imu", "tracking")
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


def _rubric(ev: dict[str, Any], out: dict[str, float]) -> None:
    from rapt.diagnose.offline import offline_scores
    from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY

    scores = offline_scores({k: ev[k] for k in READS if k in ev})
    for c in DEFAULT_TAXONOMY:
        out[f"rubric_{c.key}"] = float(scores.get(c.key, (0.0, []))[0])


def evidence_features(evidence: dict[str, Any]) -> dict[str, float]:
    """Name -> value (NaN where not computable) of one evidence package, in a fixed order.

    Reads only the sections in :data:`READS`."""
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


def feature_matrix(evidences: list[dict[str, Any]]) -> tuple[np.ndarray, list[str]]:
    """(N, F) float32 and the feature names, from evidence packages."""
    rows = [evidence_features(e) for e in evidences]
    names = list(rows[0]) if rows else []
    return np.array([[r.get(n, math.nan) for n in names] for r in rows], np.float32), names
