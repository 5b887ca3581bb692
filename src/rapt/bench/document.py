"""The benchmark report as a small document model: headings, paragraphs, lists, tables, figures.

:func:`document` turns a ``rapt-bench/1`` results dict into a list of blocks (the run's header,
Table 1 with its ablation, operating-point and per-category tables, Table 2, and the figures);
:mod:`rapt.bench.render` writes the blocks as Markdown or HTML. Numbers come from
:mod:`rapt.bench.results`; a missing one is shown as "–".
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rapt.bench import figures
from rapt.bench.config import LABELS
from rapt.bench.results import (
    SCHEMA,
    categories_of,
    category_stats,
    detectors,
    get,
    minutes,
    num,
    rate,
    runs,
    seeds,
    stat,
)

DASH = "–"

# --------------------------------------------------------------------------- formatting


def fmt(x: Any, nd: int = 3) -> str:
    v = num(x)
    return DASH if v is None else f"{v:.{nd}f}"


def pct(x: Any) -> str:
    v = num(x)
    return DASH if v is None else f"{100 * v:.1f}%"


def count(x: Any) -> str:
    v = num(x)
    return DASH if v is None else f"{v:.0f}"


def pm(mean: Any, std: Any, nd: int = 3) -> str:
    """``0.742 ± 0.021``; the mean alone when the std is unknown; "–" without a mean."""
    if num(mean) is None:
        return DASH
    return fmt(mean, nd) if num(std) is None else f"{fmt(mean, nd)} ± {fmt(std, nd)}"


def _duration(s: Any) -> str:
    v = num(s)
    if v is None:
        return DASH
    h, rem = divmod(int(round(v)), 3600)
    return f"{v:.0f} s" + (
        f" ({h} h {rem // 60} min)" if h else f" ({rem // 60} min {rem % 60} s)" if v >= 60 else ""
    )


# --------------------------------------------------------------------------- blocks


@dataclass
class Table:
    """A table rendered to both Markdown and HTML; ``bold`` holds (row, column) cells."""

    header: list[str]
    rows: list[list[str]] = field(default_factory=list)
    bold: set[tuple[int, int]] = field(default_factory=set)
    groups: set[int] = field(default_factory=set)  # rows that start a group (a rule above)
    left: int = 1  # the first ``left`` columns are text, the rest right-aligned

    def bold_best(self, col: int, values: list[float | None], higher: bool = True) -> None:
        """Bold every row of ``col`` whose value ties the best of ``values`` (one per row)."""
        vs = [v for v in values if v is not None]
        if vs:
            best = max(vs) if higher else min(vs)
            self.bold |= {
                (i, col) for i, v in enumerate(values) if v is not None and math.isclose(v, best)
            }


@dataclass
class Figure:
    id: str
    caption: str
    draw: Callable[[dict], bytes | None]


# ("h1" | "h2" | "h3" | "p" | "ul" | "table", payload); "figure" and "figure-h3" (a heading over
# figures only) appear in the HTML alone
Block = tuple[str, Any]


def _method(d: dict[str, str]) -> str:
    return (
        LABELS.get(d["detector"])
        or re.sub(r"\s*(hybrid|model[ _-]?only)\s*$", "", d["label"])
        or d["key"]
    )


def _order(dets: list[dict[str, str]]) -> list[dict[str, str]]:
    """Grouped by detector (first-appearance order), model only before hybrid."""
    names = list(dict.fromkeys(d["detector"] for d in dets))
    rank = {"model_only": 0, "hybrid": 1}
    return sorted(dets, key=lambda d: (names.index(d["detector"]), rank.get(d["variant"], 2)))


# --------------------------------------------------------------------------- sections


def _header(results: dict) -> list[Block]:
    task, policy = results.get("task", DASH), results.get("policy", DASH)
    title = f"RAPT benchmark: {task} task, {policy} policy" + (
        " (quick run)" if results.get("quick") else ""
    )
    m = results.get("machine") if isinstance(results.get("machine"), dict) else {}
    machine = ", ".join(
        s
        for s in (
            str(m["cpu"]) if m.get("cpu") else "",
            f"{m['cores']} cores" if m.get("cores") is not None else "",
            f"Python {m['python']}" if m.get("python") else "",
            str(m["platform"]) if m.get("platform") else "",
            f"torch threads: {m['torch_threads']}" if m.get("torch_threads") is not None else "",
        )
        if s
    )
    run_seeds = seeds(results)
    cmd = results.get("command")
    items = [
        f"Seeds: {', '.join(str(s) for s in run_seeds) if run_seeds else DASH} ({len(run_seeds)})",
        f"Machine: {machine or DASH}",
        f"Command: `{cmd}`" if isinstance(cmd, str) and cmd else f"Command: {DASH}",
        f"Started: {results.get('started') or DASH}; run time {_duration(results.get('wall_s'))}",
    ]
    if results.get("schema") != SCHEMA:
        items.append(f"Schema: {results.get('schema', DASH)} (this report reads {SCHEMA})")
    blocks: list[Block] = [("h1", title), ("ul", items)]
    s = get(results, "protocol_a", "setup")
    if isinstance(s, dict):
        blocks.append(
            (
                "p",
                f"Protocol A (simulation), per seed: {count(s.get('train_episodes'))} training episodes "
                f"({count(s.get('val_episodes'))} of them for validation) of {fmt(s.get('episode_s'), 0)} s, "
                f"{count(s.get('calib_episodes'))} calibration episodes, and a test set of "
                f"{count(s.get('test_nominal'))} nominal and {count(s.get('test_faulted'))} faulted "
                f"episodes of {fmt(s.get('test_episode_s'), 0)} s. Safety Score: TPR at "
                f"{pct(s.get('fpr'))} episode FPR.",
            )
        )
    return blocks


def _resolution_note(results: dict) -> str:
    s = get(results, "protocol_a", "setup")
    n, res, target = num(get(s, "test_nominal")), num(get(s, "resolution")), num(get(s, "fpr"))
    res = res if res is not None else (1.0 / n if n else None)
    if res is None:
        return f"Resolution of the episode FPR: {DASH} (no nominal test-set size in the results)."
    note = f"Resolution: the episode FPR moves in steps of 1/test_nominal = {res:.3f}"
    note += f" ({n:.0f} nominal test episodes per seed)" if n else ""
    if target is not None:
        allowed = math.floor(target / res + 1e-9)
        note += (
            f", so the {pct(target)} target allows no false positive"
            if allowed == 0
            else f", so the {pct(target)} target allows {allowed} false positive(s)"
        )
    return note + "."


def _table1(results: dict) -> list[Block]:
    dets = _order(detectors(results))
    run_seeds = seeds(results)
    cols = [
        ("latency_ms", "Latency (ms)", None),
        ("step_auroc", "Step AUROC ↑", True),
        ("episode_auroc", "Episode AUROC ↑", True),
        ("safety_score", "Safety Score ↑", True),
        ("detection_delay_s", "Detection delay (s)", None),
        ("fall_detected", "Detected before fall ↑", True),
        ("fall_lead_s", "Median fall lead (s)", None),
    ]
    t = Table(["Method"] + [c[1] for c in cols])
    stats = {d["key"]: {m: stat(results, d["key"], m) for m, _, _ in cols} for d in dets}
    prev = None
    for i, d in enumerate(dets):
        t.rows.append([d["label"]] + [pm(*stats[d["key"]][m]) for m, _, _ in cols])
        if prev is not None and d["detector"] != prev:
            t.groups.add(i)
        prev = d["detector"]
    for j, (m, _, higher) in enumerate(cols, start=1):
        if higher is not None:
            t.bold_best(j, [stats[d["key"]][m][0] for d in dets], higher)
    task = results.get("task", DASH)
    caption = (
        f"**Table 1. Safety and performance, Protocol A (simulation, {task} task).** Mean ± std over "
        f"{len(run_seeds) or DASH} seeds; best per column in bold. Model only / hybrid: without / with the "
        "range detector. Safety Score: TPR at the target episode FPR. Detection delay: median seconds "
        "from fault onset to the alarm over detected faulted episodes. Falls: share of the faulted "
        "episodes that fell which were detected before the fall, and the median lead time."
    )
    blocks: list[Block] = [("h2", "Protocol A: simulation"), ("p", caption)]
    if not dets:
        return blocks + [("p", f"No detector results. {DASH}")]
    by_seed: dict[Any, float] = {}
    for r in runs(results):
        n = num(get(r, "falls", "n"))
        if n is not None:
            by_seed.setdefault(r.get("seed"), n)  # the same test episodes for every detector
    note = _resolution_note(results)
    if by_seed:
        note += (
            f" {sum(by_seed.values()):.0f} faulted test episodes fell over {len(by_seed)} seed(s)."
        )
    blocks += [("table", t), ("p", note)]
    # the paper's ablation columns: Safety Score without / with the range detector
    methods = list(dict.fromkeys(d["detector"] for d in dets))
    ab = Table(
        [
            "Method",
            "Safety Score: model only",
            "Safety Score: hybrid",
            "Episode AUROC: model only",
            "Episode AUROC: hybrid",
        ]
    )
    vals: list[list[float | None]] = [[] for _ in range(4)]
    for name in methods:
        keyed = {d["variant"]: d for d in dets if d["detector"] == name}
        row = [_method(next(iter(keyed.values())))]
        for j, (metric, var) in enumerate(
            [
                ("safety_score", "model_only"),
                ("safety_score", "hybrid"),
                ("episode_auroc", "model_only"),
                ("episode_auroc", "hybrid"),
            ]
        ):
            mean, std = stat(results, keyed[var]["key"], metric) if var in keyed else (None, None)
            row.append(pm(mean, std))
            vals[j].append(mean)
        ab.rows.append(row)
    for j, v in enumerate(vals, start=1):
        ab.bold_best(j, v)
    blocks += [
        ("p", "**Ablation (the paper's last two columns of Table 1): model only against hybrid.**"),
        ("table", ab),
    ]
    # the calibrated operating point, summed over seeds
    op = Table(["Method", "TP", "FN", "TN", "FP", "TPR ↑", "FPR ↓"])
    for i, d in enumerate(dets):
        sums = {}
        for c in ("tp", "fn", "tn", "fp"):
            vs = [num(get(r, "operating_point", c)) for r in runs(results, d["key"])]
            vs = [v for v in vs if v is not None]
            sums[c] = sum(vs) if vs else None
        op.rows.append(
            [d["label"]]
            + [count(sums[c]) for c in ("tp", "fn", "tn", "fp")]
            + [pct(rate(sums["tp"], sums["fn"])), pct(rate(sums["fp"], sums["tn"]))]
        )
        if i and d["detector"] != dets[i - 1]["detector"]:
            op.groups.add(i)
    blocks += [
        (
            "p",
            f"**Operating point at the calibrated threshold** (test episodes summed over {len(run_seeds) or DASH} seeds).",
        ),
        ("table", op),
    ]
    return blocks


def _categories(results: dict) -> list[Block]:
    dets = _order(detectors(results))
    cats = categories_of(results)
    if not cats:
        return [("h3", "Per-category TPR"), ("p", f"No per-category results. {DASH}")]
    stats = {d["key"]: category_stats(results, d["key"]) for d in dets}
    t = Table(["Category"] + [d["key"] for d in dets])
    for i, c in enumerate(cats):
        means = [stats[d["key"]].get(c, (None, None))[0] for d in dets]
        t.rows.append([c] + [fmt(m) for m in means])
        known = [m for m in means if m is not None]
        t.bold |= {
            (i, j + 1) for j, m in enumerate(means) if m is not None and math.isclose(m, max(known))
        }
    return [
        ("h3", "Per-category TPR"),
        (
            "p",
            f"**TPR per fault category at the calibrated threshold**, mean over {len(seeds(results)) or DASH} "
            "seeds; best per category in bold.",
        ),
        ("table", t),
    ]


def _table2(results: dict) -> list[Block]:
    pb = results.get("protocol_b")
    if not isinstance(pb, dict):
        return [
            ("h2", "Protocol B: shifted deployment domain"),
            ("p", "Protocol B is not in these results (Protocol A only)."),
        ]
    rows = (
        [r for r in pb.get("rows", []) if isinstance(r, dict)]
        if isinstance(pb.get("rows"), list)
        else []
    )
    dom = pb.get("domain") if isinstance(pb.get("domain"), dict) else {}
    params = ", ".join(f"{k} = {v}" for k, v in dom.items() if k != "description")
    cal = pb.get("calibration") if isinstance(pb.get("calibration"), dict) else {}
    intro = (
        f"Deployment domain: {dom.get('description') or DASH}"
        + (f" ({params})" if params else "")
        + ". "
        f"**deployment**: thresholds recalibrated on {count(cal.get('runs'))} nominal runs of "
        f"{fmt(cal.get('seconds'), 0)} s in that domain; **sim**: the thresholds calibrated in simulation."
    )
    caption = (
        "**Table 2. Protocol B: anomaly detection in the shifted domain.** Episode-level TPR and FPR "
        "with confusion counts per subset; *all* pools the nominal subsets and the anomalous one."
    )
    t = Table(
        ["Method", "Calibration", "Subset", "Episodes", "TPR ↑", "FPR ↓", "TP", "FN", "TN", "FP"],
        left=3,
    )
    order = {d["key"]: i for i, d in enumerate(_order(detectors(results)))}
    labels = {d["key"]: d["label"] for d in detectors(results)}
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((str(r.get("key", DASH)), str(r.get("calibration", DASH))), []).append(r)
    cal_rank = {"deployment": 0, "sim": 1}

    def subset_rank(r: dict) -> tuple[int, float, str]:
        m = minutes(r.get("subset"))
        return (0, m, "") if m is not None else (1, 0.0, str(r.get("subset")))

    prev_key = None
    for key, calib in sorted(
        groups, key=lambda g: (order.get(g[0], len(order)), cal_rank.get(g[1], 2), g[1])
    ):
        rs = sorted(groups[key, calib], key=subset_rank)
        tot = dict.fromkeys(("tp", "fn", "tn", "fp", "episodes"), 0.0)
        seen = dict.fromkeys(tot, False)
        for k, r in enumerate(rs):
            tpr = num(r.get("tpr"))
            fpr = num(r.get("fpr"))
            tpr = (
                rate(r.get("tp"), r.get("fn"))
                if tpr is None and minutes(r.get("subset")) is None
                else tpr
            )
            fpr = rate(r.get("fp"), r.get("tn")) if fpr is None else fpr
            if k == 0:
                t.groups.add(len(t.rows))
            t.rows.append(
                [
                    labels.get(key, key) if key != prev_key else "",
                    calib if k == 0 else "",
                    str(r.get("subset", DASH)),
                ]
                + [count(r.get("episodes")), pct(tpr), pct(fpr)]
                + [count(r.get(c)) for c in ("tp", "fn", "tn", "fp")]
            )
            prev_key = key
            nominal = minutes(r.get("subset")) is not None
            for c in tot:
                # nominal subsets contribute TN / FP, the anomalous subset TP / FN
                if num(r.get(c)) is not None and (
                    c == "episodes" or (c in ("tn", "fp")) == nominal
                ):
                    tot[c] += num(r.get(c))
                    seen[c] = True
        if len(rs) > 1:
            tv = {c: tot[c] if seen[c] else None for c in tot}
            t.rows.append(
                [
                    "",
                    "",
                    "*all*",
                    count(tv["episodes"]),
                    pct(rate(tv["tp"], tv["fn"])),
                    pct(rate(tv["fp"], tv["tn"])),
                ]
                + [count(tv[c]) for c in ("tp", "fn", "tn", "fp")]
            )
    blocks: list[Block] = [
        ("h2", "Protocol B: shifted deployment domain"),
        ("p", intro),
        ("p", caption),
    ]
    return blocks + ([("table", t)] if t.rows else [("p", f"No Protocol B rows. {DASH}")])


_FIGURES = {
    "roc": Figure("fig-roc", "Episode-level ROC curves per detector: the first seed solid, the other seeds faint; "
                  "dotted diagonal: chance; dashed: the target FPR.", figures.roc),
    "latency": Figure("fig-latency", "Per-step latency of each detector: median (bar, ± std over seeds) and p99 (tick); "
                      "model only lighter.", figures.latency),
    "categories": Figure("fig-categories", "TPR per fault category at the calibrated threshold (mean ± std over seeds).",
                         figures.categories),
    "traces": Figure("fig-traces", "Risk traces of example faulted episodes, a line per detector (model only dashed): "
                     "red dashed, the fault onset; black dotted and triangle, the fall; grey, the alarm threshold 1.0.",
                     figures.traces),
    "protocol_b": Figure("fig-protocol-b", "Protocol B: episode FPR against the duration of the nominal run, thresholds "
                         "calibrated in the deployment domain (solid, circles) against simulation thresholds (dashed, squares).",
                         figures.protocol_b),
}  # fmt: skip


def document(results: dict) -> list[Block]:
    """The report as blocks, in order; any content of ``results`` gives a document."""
    if not isinstance(results, dict):
        results = {}
    blocks = _header(results)
    blocks += _table1(results)
    blocks += [("figure", _FIGURES["roc"]), ("figure", _FIGURES["latency"])]
    blocks += _categories(results) + [("figure", _FIGURES["categories"])]
    blocks += [("figure-h3", "Example episodes"), ("figure", _FIGURES["traces"])]
    blocks += _table2(results)
    if isinstance(results.get("protocol_b"), dict):
        blocks.append(("figure", _FIGURES["protocol_b"]))
    return blocks
