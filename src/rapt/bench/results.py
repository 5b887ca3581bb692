"""Statistics of a ``rapt-bench/1`` results dict, for the report's tables and figures.

Every reader here tolerates a partial or quick run: a missing field, a null, NaN or non-numeric
value gives ``None`` (or an empty list), never an exception.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

SCHEMA = "rapt-bench/1"
# metric in protocol_a.summary[key] -> where a run holds the per-seed value
_RUN_FIELD = {
    "step_auroc": ("step_auroc",),
    "episode_auroc": ("episode_auroc",),
    "safety_score": ("safety_score",),
    "detection_delay_s": ("detection_delay", "median_s"),
    "fall_detected": ("falls", "detected_before_fall"),
    "fall_lead_s": ("falls", "median_lead_s"),
}


def num(x: Any) -> float | None:
    """A finite float, or ``None`` for a missing, null, NaN, infinite or non-numeric value."""
    if isinstance(x, bool) or x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def get(d: Any, *path: str) -> Any:
    """``d[path[0]][path[1]]...``, or ``None`` as soon as a level is missing or not a dict."""
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def runs(results: dict, key: str | None = None) -> list[dict]:
    """Protocol A's per-seed runs (the dict entries only), all of them or those of ``key``."""
    rs = get(results, "protocol_a", "runs")
    rs = [r for r in rs if isinstance(r, dict)] if isinstance(rs, list) else []
    return rs if key is None else [r for r in rs if r.get("key") == key]


def detectors(results: dict) -> list[dict[str, str]]:
    """The detector keys in report order: ``protocol_a.detectors`` first, then any key that only
    the summary, the runs, the examples or Protocol B mention; each with detector, variant and
    label filled in."""
    out: dict[str, dict[str, str]] = {}
    listed = get(results, "protocol_a", "detectors")
    for d in listed if isinstance(listed, list) else []:
        if isinstance(d, dict) and isinstance(d.get("key"), str):
            out.setdefault(d["key"], dict(d))
    extra: list[Any] = []
    summary = get(results, "protocol_a", "summary")
    extra += list(summary) if isinstance(summary, dict) else []
    for section, field in (("runs", None), ("examples", "risk")):
        items = get(results, "protocol_a", section)
        for it in items if isinstance(items, list) else []:
            if field is None:
                extra.append(get(it, "key"))
            elif isinstance(get(it, field), dict):
                extra += list(it[field])
    rows = get(results, "protocol_b", "rows")
    extra += [get(r, "key") for r in (rows if isinstance(rows, list) else [])]
    for k in extra:
        if isinstance(k, str) and k not in out:
            out[k] = {"key": k}
    for k, d in out.items():
        det, _, var = k.partition("/")
        d.setdefault("detector", det)
        d.setdefault("variant", var)
        if not isinstance(d.get("label"), str) or not d["label"]:
            d["label"] = k
    return list(out.values())


def stat(results: dict, key: str, metric: str) -> tuple[float | None, float | None]:
    """(mean, std) over seeds of ``metric``: ``protocol_a.summary``'s, else (the metric absent
    there) computed from the runs."""
    if metric == "latency_ms":
        return latency_stats(results, key)[:2]
    s = get(results, "protocol_a", "summary", key, metric)
    if isinstance(s, dict):  # the summary's word, NaN included: a NaN there is not recomputed
        return num(s.get("mean")), num(s.get("std"))
    if s is not None:
        return num(s), None
    vals = (
        [num(get(r, *_RUN_FIELD[metric])) for r in runs(results, key)]
        if metric in _RUN_FIELD
        else []
    )
    vals = [v for v in vals if v is not None]
    return (float(np.mean(vals)), float(np.std(vals))) if vals else (None, None)


def seeds(results: dict) -> list[Any]:
    """The run's seeds: as listed, else those its runs name."""
    listed = results.get("seeds")
    if isinstance(listed, list):
        return listed
    return sorted({r.get("seed") for r in runs(results) if num(r.get("seed")) is not None})


def latency_stats(results: dict, key: str) -> tuple[float | None, float | None, float | None]:
    """The per-step latency of ``key`` in ms: the median's mean and std over seeds, the p99's
    mean; the summary's, else computed from the runs."""
    s = get(results, "protocol_a", "summary", key, "latency_ms")
    mean = std = p99 = None
    if isinstance(s, dict):
        med = s["median"] if isinstance(s.get("median"), dict) else s
        mean, std = num(get(med, "mean")), num(get(med, "std"))
        p99 = num(get(s, "p99", "mean")) if isinstance(s.get("p99"), dict) else None
    s99 = get(results, "protocol_a", "summary", key, "latency_p99_ms")  # scoring.summarize's
    if isinstance(s99, dict):
        p99 = num(s99.get("mean"))
    rs = runs(results, key)
    meds = [v for v in (num(get(r, "latency_ms", "median")) for r in rs) if v is not None]
    p99s = [v for v in (num(get(r, "latency_ms", "p99")) for r in rs) if v is not None]
    if not isinstance(s, dict) and meds:
        mean, std = float(np.mean(meds)), float(np.std(meds))
    if not isinstance(get(s, "p99"), dict) and not isinstance(s99, dict) and p99s:
        p99 = float(np.mean(p99s))
    return mean, std, p99


def category_stats(results: dict, key: str) -> dict[str, tuple[float | None, float | None]]:
    """Per-category TPR (mean, std) over seeds: the summary's, else computed from the runs."""
    summ = get(results, "protocol_a", "summary", key, "per_category_tpr")
    out: dict[str, tuple[float | None, float | None]] = {}
    if isinstance(summ, dict) and summ:
        for c, s in summ.items():
            out[c] = (
                (num(get(s, "mean")), num(get(s, "std"))) if isinstance(s, dict) else (num(s), None)
            )
        return out
    vals: dict[str, list[float]] = {}
    for r in runs(results):
        pc = r.get("per_category_tpr")
        if r.get("key") == key and isinstance(pc, dict):
            for c, v in pc.items():
                vals.setdefault(c, [])
                if num(v) is not None:
                    vals[c].append(float(v))
    for c, vs in vals.items():
        out[c] = (float(np.mean(vs)), float(np.std(vs))) if vs else (None, None)
    return out


def categories_of(results: dict) -> list[str]:
    """Fault categories in the order the results first name them."""
    cats: list[str] = []
    for d in detectors(results):
        for c in category_stats(results, d["key"]):
            if c not in cats:
                cats.append(c)
    return cats


def minutes(subset: Any) -> float | None:
    """``"nominal 10 min"`` -> 10.0; ``None`` for any other subset."""
    m = (
        re.fullmatch(r"\s*nominal\s+([0-9.]+)\s*min\s*", subset)
        if isinstance(subset, str)
        else None
    )
    return num(m.group(1)) if m else None


def rate(a: Any, b: Any) -> float | None:
    """``a / (a + b)`` from counts, ``None`` when either is missing or both are zero."""
    a, b = num(a), num(b)
    return a / (a + b) if a is not None and b is not None and a + b > 0 else None
