"""Diagnosis accuracy on labelled, detected faulted episodes: top-1, top-3, confusion, per class.

Two ways in:

* ``python -m rapt.diagnose.evaluate --library LIB --split test [--model MODEL] [--table]``
  (or ``rapt diagnose evaluate``): scores a fault-library split (``rapt diagnose library``)
  with the learned model and, from the same features, the offline rubric;
* ``python -m rapt.diagnose.evaluate CHECKPOINT EPISODES [--table]``: the offline rubric on an
  episode file, building each evidence package (the rubric's original benchmark).

``--variants held_out`` / ``standard`` restricts a split to the held-out fault variants
(:func:`is_held_out_variant`) or to the others.
"""

from __future__ import annotations

import collections
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

HELD_OUT_JOINTS = ("left_knee", "right_elbow", "waist_roll", "left_shoulder_roll", "right_ankle_pitch")
"""Joints no training episode has a fault on: a fault naming one is a held-out variant."""
HELD_OUT_SEVERITY = 0.9
"""Severities at or above this are held out of training (an extrapolation in fault size)."""


def is_held_out_variant(fault_params: dict[str, Any] | None) -> bool:
    """True for a fault of a severity or on a joint that training never sees."""
    fp = fault_params or {}
    if float(fp.get("severity", 0.0)) >= HELD_OUT_SEVERITY:
        return True
    joints = list(fp.get("joints") or []) + ([fp["joint"]] if fp.get("joint") else [])
    return any(j in HELD_OUT_JOINTS for j in joints)


def scores(ranked: Sequence[Sequence[str]], truth: Sequence[str]) -> dict[str, Any]:
    """top1, top3, n, confusion {true: {top-1: count}} and per-class rows, from rankings."""
    conf: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    per: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0, 0])
    for keys, want in zip(ranked, truth, strict=True):
        conf[want][keys[0]] += 1
        per[want][0] += 1
        per[want][1] += keys[0] == want
        per[want][2] += want in keys[:3]
    n = len(truth)
    return {
        "n": n,
        "top1": sum(v[1] for v in per.values()) / max(n, 1),
        "top3": sum(v[2] for v in per.values()) / max(n, 1),
        "confusion": {k: dict(v) for k, v in sorted(conf.items())},
        "per_class": {k: {"n": v[0], "top1": v[1], "top3": v[2]} for k, v in sorted(per.items())},
    }


def rubric_rankings(X: np.ndarray, names: list[str]) -> list[list[str]]:
    """The offline rubric's top-3 per row, from its ``rubric_*`` feature columns."""
    cols = [(j, n.removeprefix("rubric_")) for j, n in enumerate(names) if n.startswith("rubric_")]
    out = []
    for row in X:
        order = sorted(cols, key=lambda c: -float(np.nan_to_num(row[c[0]])))
        out.append([k for _, k in order[:3]])
    return out


def model_rankings(model, X: np.ndarray, names: list[str]) -> list[list[str]]:
    """The learned model's top-3 per row (features aligned to the model by name)."""
    from rapt.diagnose.library import Split, align

    Xa = align(Split(X, names, [""] * len(X), [{}] * len(X)), model.feature_names)
    p = model.predict_proba(Xa)
    return [[model.classes[c] for c in np.argsort(-r)[:3]] for r in p]


def select_splits(library, spec: str):
    """The splits named by ``spec`` (comma-separated names, globs allowed: ``train-*``), as one."""
    import fnmatch
    from pathlib import Path

    from rapt.diagnose.library import concat, load_split
    from rapt.errors import DataError

    known = sorted(p.name.split(".")[0] for p in Path(library).glob("*.features.npz"))
    names = [n for pat in spec.split(",") for n in known if fnmatch.fnmatchcase(n, pat.strip())]
    if not names:
        raise DataError(f"{library}: no split matches {spec!r}; known: {', '.join(known) or 'none'}")
    return concat([load_split(library, n) for n in dict.fromkeys(names)])


def evaluate_split(library, split: str, model_dir=None, variants: str = "all") -> dict[str, Any]:
    """Scores of the learned model (when given) and of the rubric on library split(s) ``split``
    (see :func:`select_splits`); ``variants``: all, held_out or standard."""
    if variants not in ("all", "held_out", "standard"):
        from rapt.errors import ConfigError

        raise ConfigError(f"variants={variants!r}; choose all, held_out or standard")
    s = select_splits(library, split)
    if variants != "all":
        held = np.array([is_held_out_variant(r.get("fault_params")) for r in s.rows], bool)
        s = s.subset(held if variants == "held_out" else ~held)
    out: dict[str, Any] = {"split": split, "variants": variants,
                           "rubric": scores(rubric_rankings(s.X, s.feature_names), s.labels)}  # fmt: skip
    if model_dir is not None:
        from rapt.diagnose.classifier import DiagnosisModel

        model = DiagnosisModel.load(model_dir)
        out["model"] = scores(model_rankings(model, s.X, s.feature_names), s.labels)
    return out


def offline_accuracy(ckpt, episodes) -> dict[str, Any]:
    """The offline rubric on an episode file: top1, top3, n, confusion, per class."""
    from rapt.diagnose.offline import offline_rank
    from rapt.diagnose.taxonomy import SIM_FAULT_TO_CAUSE
    from rapt.explain.evidence import build_evidence, detect

    ranked, truth = [], []
    for i in range(len(episodes)):
        ep = episodes[i]
        want = SIM_FAULT_TO_CAUSE.get(ep.fault)
        if want is None:
            continue
        det = detect(ckpt, episodes, i)
        if det["step"] is None or det["step"] < ep.onset:
            continue
        ev = build_evidence(ckpt, episodes, i, keyframe=False, detection=det)
        ranked.append([r["key"] for r in offline_rank(ev)])
        truth.append(want)
    return scores(ranked, truth)


def markdown(result: dict[str, Any]) -> str:
    """Top-1 / top-3, the per-class table and the confusion (correct top-1 counts in bold)."""
    n = result["n"]
    lines = [
        f"top-1 {result['top1']:.1%} ({round(result['top1'] * n)}/{n}), "
        f"top-3 {result['top3']:.1%} ({round(result['top3'] * n)}/{n})",
        "",
        "| true | n | top-1 | top-3 | top-1 predictions |",
        "|---|---|---|---|---|",
    ]
    for want, got in result["confusion"].items():
        pc = result["per_class"][want]
        cells = [
            f"**{k} {c}**" if k == want else f"{k} {c}"
            for k, c in sorted(got.items(), key=lambda kv: (kv[0] != want, -kv[1]))
        ]
        lines.append(f"| {want} | {pc['n']} | {pc['top1']} | {pc['top3']} | {', '.join(cells)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m rapt.diagnose.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("paths", nargs="*", help="CHECKPOINT EPISODES (rubric on an episode file)")
    ap.add_argument("--library", help="fault library directory")
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", help="diagnosis model directory (rapt diagnose train)")
    ap.add_argument("--variants", choices=("all", "held_out", "standard"), default="all")
    ap.add_argument("--table", action="store_true", help="Markdown instead of JSON")
    a = ap.parse_args(argv)
    if a.library:
        res = evaluate_split(a.library, a.split, a.model, a.variants)
        if a.table:
            for who in ("model", "rubric"):
                if who in res:
                    print(f"### {who}: {a.split} ({a.variants})\n\n{markdown(res[who])}\n")
        else:
            print(json.dumps(res, indent=1))
        return
    if len(a.paths) != 2:
        ap.error("give --library LIB, or CHECKPOINT EPISODES")
    from rapt.checkpoint import Checkpoint
    from rapt.data.episodes import Episodes

    res = offline_accuracy(Checkpoint.load(a.paths[0]), Episodes.load(a.paths[1]))
    print(markdown(res) if a.table else json.dumps(res, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
