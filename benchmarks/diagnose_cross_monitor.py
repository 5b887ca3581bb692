"""The learned diagnosis across monitors: the same faulted episodes through several monitors.

Three steps (each a sub-command; docs/explain.md "Features across monitors" has the numbers)::

    python benchmarks/diagnose_cross_monitor.py build --library L \\
        --monitor A=monA/ --monitor B=monB/ --monitor C=monC/ \\
        --episodes train=f9150.npz,f9151.npz --episodes val=f9210.npz,f9211.npz
    python benchmarks/diagnose_cross_monitor.py shift --library L --role val   # what moves
    python benchmarks/diagnose_cross_monitor.py cross --library L --eval val   # A+B -> C, ...

``build`` scores every episode file with every monitor into the library as splits named
``<role>-<monitor>-<file stem>`` (``rapt.diagnose.library.build_split``, evidence stored).

``shift`` pairs the rows of two monitors that come from the same episode (both detected it after
the onset) and reports, per feature and per feature group, how far the feature moves between the
monitors: the median absolute difference over the pooled interquartile range (0: the same value;
1: a typical between-episode spread) and the rank correlation across episodes.

``cross`` trains the classifier (default ``TrainConfig``; the held-out fault variants removed
from training as for the shipped model) on the ``train`` splits of all monitors but one, fits its
temperature on their ``val`` splits and scores the left-out monitor's ``--eval`` splits, for each
rotation and each feature set; beside it, the model trained on the left-out monitor's own train
splits (the within-monitor reference) and the shipped ``g1-v1``.

``size`` is a control for ``cross``: one other monitor with twice the training episodes (its
``train`` and ``train8`` splits) against two monitors with ``train`` each.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

GROUPS = (
    ("risk and gates", ("det_", "gate_", "risk_")),
    ("saliency", ("sal_",)),
    ("signatures", ("sig",)),
    ("physical checks", ("frozen_", "replayed_", "pv_", "imu_", "trk_", "checks_")),
    ("rubric", ("rubric_",)),
    ("monitor-relative (new)", ("m_",)),
    ("episode", ("ep_",)),
)


def group_of(name: str) -> str:
    for g, prefixes in GROUPS:
        if name.startswith(prefixes):
            return g
    return "other"


def _splits(library: Path, role: str, monitor: str) -> list[str]:
    return sorted(p.name.split(".")[0] for p in library.glob(f"{role}-{monitor}-*.features.npz"))


def _monitors(library: Path) -> list[str]:
    return sorted({p.name.split("-")[1] for p in library.glob("*-*-*.features.npz")})


_CACHE: dict = {}


def load(library: Path, role: str, monitor: str, feature_set: str):
    """One monitor's rows of ``role`` with the features of ``feature_set``, from stored evidence.

    ``feature_set`` is a name of ``rapt.diagnose.features.FEATURE_SETS`` or ``SET-a+b+...``:
    that set without the features named or prefixed by ``a``, ``b``, ... (for comparing
    candidate sets on validation)."""
    base, _, drop = feature_set.partition("-")
    key = (str(library), role, monitor, base)
    if key not in _CACHE:
        _CACHE[key] = _load(library, role, monitor, base)
    s = _CACHE[key]
    if not drop:
        return s
    gone = tuple(drop.split("+"))
    keep = [n for n in s.feature_names if not n.startswith(gone)]
    from rapt.diagnose.library import Split, align

    return Split(align(s, keep), keep, s.labels, s.rows)


def _load(library: Path, role: str, monitor: str, feature_set: str):
    from rapt.diagnose.features import feature_matrix
    from rapt.diagnose.library import Split, load_evidence, load_split

    parts = []
    for name in _splits(library, role, monitor):
        old = load_split(library, name)
        ev = load_evidence(library, name) or []
        X, names = feature_matrix(ev, feature_set) if ev else (old.X[:, :0], [])
        parts.append(Split(X, names, old.labels, old.rows))
    if not parts:
        raise SystemExit(f"{library}: no splits {role}-{monitor}-*")
    from rapt.diagnose.library import concat

    return concat(parts)


# ---------------------------------------------------------------------------------- build
def cmd_build(a) -> None:
    from rapt.checkpoint import Checkpoint
    from rapt.diagnose.library import build_split

    lib = Path(a.library)
    for spec in a.monitor:
        mname, path = spec.split("=", 1)
        ckpt = Checkpoint.load(path)
        for eps in a.episodes:
            role, files = eps.split("=", 1)
            for f in files.split(","):
                split = f"{role}-{mname}-{Path(f).stem}"
                if (lib / f"{split}.features.npz").exists() and not a.force:
                    continue
                s = build_split(lib, split, ckpt, [f], feature_set="all")
                info = json.loads((lib / f"{split}.split.json").read_text())
                info["monitor_path"] = str(path)
                (lib / f"{split}.split.json").write_text(json.dumps(info, indent=2))
                print(f"{split}: {len(s)} detected ({info['counts']}, {info['seconds']} s)",
                      flush=True)


# ---------------------------------------------------------------------------------- shift
def paired(a_split, b_split):
    """Row indices of the episodes both splits hold (same source file and index)."""
    key_b = {(r["source"], r["index"]): j for j, r in enumerate(b_split.rows)}
    pairs = [(i, key_b[(r["source"], r["index"])]) for i, r in enumerate(a_split.rows)
             if (r["source"], r["index"]) in key_b]  # fmt: skip
    return np.array([p[0] for p in pairs], int), np.array([p[1] for p in pairs], int)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 5 or np.nanstd(x[ok]) == 0 or np.nanstd(y[ok]) == 0:
        return math.nan
    rx = np.argsort(np.argsort(x[ok])).astype(float)
    ry = np.argsort(np.argsort(y[ok])).astype(float)
    return float(np.corrcoef(rx, ry)[0, 1])


def feature_shift(xa: np.ndarray, xb: np.ndarray) -> dict[str, float]:
    """How one feature moves between two monitors over paired episodes."""
    ok = np.isfinite(xa) & np.isfinite(xb)
    both = np.r_[xa[np.isfinite(xa)], xb[np.isfinite(xb)]]
    if ok.sum() < 5 or len(both) < 10:
        return {"n": int(ok.sum()), "shift": math.nan, "bias": math.nan, "rank_corr": math.nan}
    q75, q25 = np.percentile(both, [75, 25])
    iqr = max(q75 - q25, 1e-3 + 0.05 * abs(float(np.median(both))))
    d = xa[ok] - xb[ok]
    return {"n": int(ok.sum()), "shift": float(np.median(np.abs(d)) / iqr),
            "bias": float(np.median(d) / iqr), "rank_corr": _spearman(xa, xb)}  # fmt: skip


def shift_report(library: Path, role: str, monitors: list[str]) -> dict:
    data = {m: load(library, role, m, "all") for m in monitors}
    out: dict = {"role": role, "pairs": {}}
    for ma, mb in itertools.combinations(monitors, 2):
        A, B = data[ma], data[mb]
        ia, ib = paired(A, B)
        idx_b = {n: j for j, n in enumerate(B.feature_names)}
        feats = {}
        for j, n in enumerate(A.feature_names):
            if n in idx_b:
                feats[n] = feature_shift(A.X[ia, j].astype(float), B.X[ib, idx_b[n]].astype(float))
        det_a = np.array([A.rows[i]["detection"] for i in ia])
        det_b = np.array([B.rows[i]["detection"] for i in ib])
        out["pairs"][f"{ma}-{mb}"] = {
            "paired": len(ia), "rows": [len(A), len(B)],
            "detection_step_abs_diff_median": float(np.median(np.abs(det_a - det_b))) if len(ia) else None,
            "same_label_top": None, "features": feats,
        }  # fmt: skip
    # per group: the median over features of the median (over pairs) shift and rank correlation
    groups: dict[str, dict[str, list[float]]] = {}
    names = list(next(iter(out["pairs"].values()))["features"]) if out["pairs"] else []
    summary = {}
    for n in names:
        sh = [p["features"][n]["shift"] for p in out["pairs"].values() if n in p["features"]]
        rc = [p["features"][n]["rank_corr"] for p in out["pairs"].values() if n in p["features"]]
        summary[n] = {"shift": float(np.nanmedian(sh)) if np.isfinite(sh).any() else math.nan,
                      "rank_corr": float(np.nanmedian(rc)) if np.isfinite(rc).any() else math.nan}
        g = groups.setdefault(group_of(n), {"shift": [], "rank_corr": []})
        g["shift"].append(summary[n]["shift"])
        g["rank_corr"].append(summary[n]["rank_corr"])
    out["per_feature"] = summary
    out["per_group"] = {g: {"features": len(v["shift"]),
                            "shift_median": float(np.nanmedian(v["shift"])),
                            "rank_corr_median": float(np.nanmedian(v["rank_corr"]))}
                        for g, v in groups.items() if np.isfinite(v["shift"]).any()}  # fmt: skip
    return out


def cmd_shift(a) -> None:
    lib = Path(a.library)
    rep = shift_report(lib, a.role, a.monitors.split(",") if a.monitors else _monitors(lib))
    if a.json:
        Path(a.json).write_text(json.dumps(rep, indent=1))
    print(f"## Feature movement between monitors ({a.role} splits)\n")
    for k, p in rep["pairs"].items():
        print(f"- {k}: {p['paired']} episodes detected by both (of {p['rows']}); median "
              f"|detection step difference| {p['detection_step_abs_diff_median']}")
    print("\n| group | features | median shift (IQR units) | median rank correlation |")
    print("|---|---|---|---|")
    for g, v in sorted(rep["per_group"].items(), key=lambda kv: -kv[1]["shift_median"]):
        print(f"| {g} | {v['features']} | {v['shift_median']:.2f} | {v['rank_corr_median']:.2f} |")
    rows = sorted(((n, v) for n, v in rep["per_feature"].items() if np.isfinite(v["shift"])),
                  key=lambda kv: -kv[1]["shift"])  # fmt: skip
    print(f"\nMost moving features (of {len(rows)} computable):\n")
    print("| feature | shift | rank corr |\n|---|---|---|")
    for n, v in rows[: a.top]:
        print(f"| {n} | {v['shift']:.2f} | {v['rank_corr']:.2f} |")


# ---------------------------------------------------------------------------------- cross
def _train_rows(split):
    from rapt.diagnose.evaluate import is_held_out_variant

    return split.subset([not is_held_out_variant(r.get("fault_params")) for r in split.rows])


def _fit(train, val):
    from rapt.diagnose.classifier import TrainConfig, fit
    from rapt.diagnose.library import align

    return fit(train.X, train.labels, train.feature_names, align(val, train.feature_names),
               val.labels, cfg=TrainConfig())  # fmt: skip


def _score(model, split) -> dict:
    from rapt.diagnose.evaluate import model_rankings, scores

    return scores(model_rankings(model, split.X, split.feature_names), split.labels)


def cross_report(library: Path, eval_role: str, monitors: list[str], sets: list[str]) -> dict:
    from rapt.diagnose import DEFAULT_MODEL
    from rapt.diagnose.classifier import DiagnosisModel
    from rapt.diagnose.library import concat

    shipped = DiagnosisModel.load(DEFAULT_MODEL)
    rows = []
    for held in monitors:
        others = [m for m in monitors if m != held]
        for fs in sets:
            tr = concat([_train_rows(load(library, "train", m, fs)) for m in others])
            va = concat([load(library, "val", m, fs) for m in others])
            te = load(library, eval_role, held, fs)
            cross = _score(_fit(tr, va), te)
            own_tr = _train_rows(load(library, "train", held, fs))
            own_va = load(library, "val", held, fs) if eval_role != "val" else va
            own = _score(_fit(own_tr, own_va), te)
            single = [_score(_fit(_train_rows(load(library, "train", m, fs)),
                                  load(library, "val", m, fs)), te) for m in others]  # fmt: skip
            rows.append({"test_monitor": held, "train_monitors": others, "features": fs,
                         "n_train": len(tr), "n": cross["n"],
                         "cross_top1": cross["top1"], "cross_top3": cross["top3"],
                         "single_top1": float(np.mean([x["top1"] for x in single])),
                         "single_top3": float(np.mean([x["top3"] for x in single])),
                         "own_top1": own["top1"], "own_top3": own["top3"],
                         "cross_per_class": cross["per_class"]})  # fmt: skip
            print(f"{'+'.join(others)} -> {held} [{fs}]: n={cross['n']} cross "
                  f"{cross['top1']:.3f}/{cross['top3']:.3f}, one monitor "
                  f"{rows[-1]['single_top1']:.3f}/{rows[-1]['single_top3']:.3f}, own "
                  f"{own['top1']:.3f}/{own['top3']:.3f}", flush=True)
        te = load(library, eval_role, held, "v1")
        s = _score(shipped, te)
        rows.append({"test_monitor": held, "train_monitors": ["g1-v1 (its own library)"],
                     "features": "v1", "n": s["n"], "cross_top1": s["top1"],
                     "cross_top3": s["top3"]})  # fmt: skip
        print(f"g1-v1 -> {held}: {s['top1']:.3f}/{s['top3']:.3f}", flush=True)
    return {"eval": eval_role, "rows": rows}


def cmd_cross(a) -> None:
    lib = Path(a.library)
    rep = cross_report(lib, a.eval, a.monitors.split(",") if a.monitors else _monitors(lib),
                       a.sets.split(","))  # fmt: skip
    if a.json:
        Path(a.json).write_text(json.dumps(rep, indent=1))
    print("\n| tested on | trained on | features | n | top-1 / top-3 | trained on one of them "
          "(mean) | trained on the tested monitor |")
    print("|---|---|---|---|---|---|---|")

    def pct(r, k):
        return f"{100 * r[k + '_top1']:.1f} % / {100 * r[k + '_top3']:.1f} %" if k + "_top1" in r else ""

    for r in rep["rows"]:
        print(f"| {r['test_monitor']} | {'+'.join(r['train_monitors'])} | {r['features']} | {r['n']} "
              f"| {pct(r, 'cross')} | {pct(r, 'single')} | {pct(r, 'own')} |")
    sets = list(dict.fromkeys(r["features"] for r in rep["rows"] if "own_top1" in r))
    print("\n| features | mean over rotations: trained on the others | on one other | on the tested |")
    print("|---|---|---|---|")
    for fs in sets:
        rs = [r for r in rep["rows"] if r["features"] == fs and "own_top1" in r]
        m = {k: 100 * float(np.mean([r[k] for r in rs])) for k in
             ("cross_top1", "cross_top3", "single_top1", "single_top3", "own_top1", "own_top3")}
        print(f"| {fs} | {m['cross_top1']:.1f} % / {m['cross_top3']:.1f} % | {m['single_top1']:.1f} % "
              f"/ {m['single_top3']:.1f} % | {m['own_top1']:.1f} % / {m['own_top3']:.1f} % |")


def cmd_size(a) -> None:
    """Control for the training-set size: one other monitor with twice the training episodes
    (its ``train`` and ``train8`` splits) against two monitors with ``train`` each."""
    from rapt.diagnose.library import concat

    lib = Path(a.library)
    print("| tested on | trained on | features | n train | n | top-1 / top-3 |\n|---|---|---|---|---|---|")
    for pair in a.pairs.split(","):
        held, src = pair.split(":")
        for fs in a.sets.split(","):
            tr = concat([_train_rows(load(lib, r, src, fs)) for r in ("train", "train8")])
            res = _score(_fit(tr, load(lib, "val", src, fs)), load(lib, a.eval, held, fs))
            print(f"| {held} | {src} (train + train8) | {fs} | {len(tr)} | {res['n']} | "
                  f"{100 * res['top1']:.1f} % / {100 * res['top3']:.1f} % |", flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build")
    b.add_argument("--library", required=True)
    b.add_argument("--monitor", action="append", required=True, help="NAME=CHECKPOINT_DIR")
    b.add_argument("--episodes", action="append", required=True, help="ROLE=FILE[,FILE...]")
    b.add_argument("--force", action="store_true")
    s = sub.add_parser("shift")
    s.add_argument("--library", required=True)
    s.add_argument("--role", default="val")
    s.add_argument("--monitors", default="")
    s.add_argument("--top", type=int, default=15)
    s.add_argument("--json", default="")
    c = sub.add_parser("cross")
    c.add_argument("--library", required=True)
    c.add_argument("--eval", default="val", help="the role scored on the left-out monitor")
    c.add_argument("--monitors", default="")
    c.add_argument("--sets", default="v1,v2,all")
    c.add_argument("--json", default="")
    z = sub.add_parser("size")
    z.add_argument("--library", required=True)
    z.add_argument("--eval", default="val")
    z.add_argument("--pairs", default="A:C,B:A,C:A", help="TESTED:TRAINED_ON,...")
    z.add_argument("--sets", default="v1,v2")
    a = p.parse_args(argv)
    {"build": cmd_build, "shift": cmd_shift, "cross": cmd_cross, "size": cmd_size}[a.cmd](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
