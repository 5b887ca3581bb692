"""Diagnosis accuracy on labelled, detected faulted episodes: top-1, top-3, confusion, per class.

Two ways in:

* ``python -m rapt.diagnose.evaluate --library LIB --split test [--model MODEL] [--table]``
  (or ``rapt diagnose evaluate``): scores a fault-library split (``rapt diagnose library``)
  with the learned model, from the same features the offline rubric, and, where the split
  stored its evidence, the two combined (:mod:`rapt.diagnose.combine`; ``--margin``,
  ``--min-check`` override its thresholds, ``--sweep`` scores a grid of them, for choosing
  them on a validation split);
* ``python -m rapt.diagnose.evaluate CHECKPOINT EPISODES [--table]``: the offline rubric on an
  episode file, building each evidence package (the rubric's original benchmark).

``--variants held_out`` / ``standard`` restricts a split to the held-out fault variants
(:func:`is_held_out_variant`) or to the others; ``--variants implementations`` to the held-out
second implementations of the fault categories (:func:`is_held_out_implementation`, e.g. a swap
in the policy input instead of the sensor driver), which no training set ever holds
(:func:`training_split`); ``--variants trained_implementations`` to the second implementations
a model may train on (:data:`rapt.diagnose.taxonomy.TRAINABLE_ALTERNATIVES`). The four sets are
disjoint: ``standard`` and ``held_out`` hold only the standard implementations.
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


def second_implementations() -> frozenset[str]:
    """The fault names of the simulator's second implementations
    (:data:`rapt.diagnose.taxonomy.SIM_ALTERNATIVE_TO_CAUSE`)."""
    from rapt.diagnose.taxonomy import SIM_ALTERNATIVE_TO_CAUSE

    return frozenset(SIM_ALTERNATIVE_TO_CAUSE)


def held_out_implementations() -> frozenset[str]:
    """The second implementations no training set holds (all but
    :data:`rapt.diagnose.taxonomy.TRAINABLE_ALTERNATIVES`)."""
    from rapt.diagnose.taxonomy import TRAINABLE_ALTERNATIVES

    return second_implementations() - TRAINABLE_ALTERNATIVES


def _fault_of(row: dict[str, Any] | None) -> tuple[str | None, dict[str, Any]]:
    r = row or {}
    fp = (r.get("fault_params") if "fault_params" in r else r) or {}
    return r.get("fault") or fp.get("fault"), fp


def is_second_implementation(row: dict[str, Any] | None) -> bool:
    """True for a library row (or an episode's ``fault_params``) of a second implementation of
    a fault category: named as one, or recorded with an ``implementation``."""
    name, fp = _fault_of(row)
    return name in second_implementations() or bool(fp.get("implementation"))


def is_held_out_implementation(row: dict[str, Any] | None) -> bool:
    """True for a second implementation that no model may train on: any but the
    :data:`~rapt.diagnose.taxonomy.TRAINABLE_ALTERNATIVES` (an unknown one recorded with an
    ``implementation`` is held out)."""
    from rapt.diagnose.taxonomy import TRAINABLE_ALTERNATIVES

    name, _ = _fault_of(row)
    return is_second_implementation(row) and name not in TRAINABLE_ALTERNATIVES


def training_split(split, keep_variants: bool = False, implementations: bool = True):
    """The rows of ``split`` a diagnosis model may train on, and how many were removed: never a
    held-out second implementation (:func:`is_held_out_implementation`); the trainable ones
    only with ``implementations``; no held-out variant (:func:`is_held_out_variant`) unless
    ``keep_variants``."""
    held = np.array([is_held_out_implementation(r) for r in split.rows], bool)
    second = np.array([is_second_implementation(r) for r in split.rows], bool)
    impl = held | (second & (not implementations))
    var = np.array([is_held_out_variant(r.get("fault_params")) for r in split.rows], bool)
    drop = impl | (var & (not keep_variants))
    removed = {"implementations": int(impl.sum()),
               "variants": 0 if keep_variants else int((var & ~impl).sum())}  # fmt: skip
    return split.subset(~drop), removed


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


def model_rankings(model, X: np.ndarray, names: list[str], top: int = 3) -> list[list[str]]:
    """The learned model's ``top`` causes per row (features aligned to the model by name)."""
    from rapt.diagnose.library import Split, align

    Xa = align(Split(X, names, [""] * len(X), [{}] * len(X)), model.feature_names)
    p = model.predict_proba(Xa)
    return [[model.classes[c] for c in np.argsort(-r)[:top]] for r in p]


def split_names(library, spec: str) -> list[str]:
    """The split names ``spec`` selects (comma-separated names, globs allowed: ``train-*``)."""
    import fnmatch
    from pathlib import Path

    from rapt.errors import DataError

    known = sorted(p.name.split(".")[0] for p in Path(library).glob("*.features.npz"))
    names = [n for pat in spec.split(",") for n in known if fnmatch.fnmatchcase(n, pat.strip())]
    if not names:
        raise DataError(f"{library}: no split matches {spec!r}; known: {', '.join(known) or 'none'}")
    return list(dict.fromkeys(names))


def select_splits(library, spec: str):
    """The splits named by ``spec`` (see :func:`split_names`), as one."""
    from rapt.diagnose.library import concat, load_split

    return concat([load_split(library, n) for n in split_names(library, spec)])


def select_evidence(library, spec: str) -> list[dict[str, Any]] | None:
    """The stored evidence of the splits ``spec`` selects, in :func:`select_splits`' row order;
    None when one of them stored none."""
    from rapt.diagnose.library import load_evidence

    out: list[dict[str, Any]] = []
    for n in split_names(library, spec):
        ev = load_evidence(library, n)
        if ev is None:
            return None
        out += ev
    return out


def combination_inputs(model, s, evidences: list[dict[str, Any]]) -> list[tuple]:
    """Per row: (the classifier's full ranking, the rubric's scores, the direct checks' scores),
    the inputs of :func:`rapt.diagnose.combine.combine`, from the split and its evidence."""
    from rapt.diagnose.features import READS
    from rapt.diagnose.offline import direct_check_scores, offline_scores

    clf = model_rankings(model, s.X, s.feature_names, top=len(model.classes))
    out = []
    for keys, ev in zip(clf, evidences, strict=True):
        e = {k: ev[k] for k in READS if k in ev}
        e.setdefault("checks", {})
        e.setdefault("signatures", [])
        out.append((keys, offline_scores(e), direct_check_scores(e)))
    return out


def combined_rankings(inputs: list[tuple], cfg=None) -> tuple[list[list[str]], list]:
    """The combined top-3 per row and the decisions, from :func:`combination_inputs`."""
    from rapt.diagnose.combine import combine
    from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY

    order = [c.key for c in DEFAULT_TAXONOMY]
    ds = [combine(k, r, d, cfg, order=order) for k, r, d in inputs]
    return [d.keys[:3] for d in ds], ds


def combination_summary(decisions: list, truth: list[str]) -> dict[str, Any]:
    """How often the physical check changed the first place, and how often that was right or
    overruled a right classifier."""
    changed = [(d, t) for d, t in zip(decisions, truth, strict=True) if d.changed]
    return {
        "decided_by_check": sum(d.decided_by == "physical check" for d in decisions),
        "changed_top1": len(changed),
        "changed_and_right": sum(d.keys[0] == t for d, t in changed),
        "changed_overruling_right": sum(d.classifier_top == t for d, t in changed),
        "changed_by_cause": dict(collections.Counter(d.keys[0] for d, _ in changed)),
    }


def evaluate_split(library, split: str, model_dir=None, variants: str = "all",
                   combine_cfg=None) -> dict[str, Any]:  # fmt: skip
    """Scores of the learned model (when given), of the rubric and, where the splits stored
    their evidence, of the two combined (``combine_cfg``: a
    :class:`rapt.diagnose.combine.CombineConfig`, default its defaults) on library split(s)
    ``split`` (see :func:`select_splits`); ``variants``: all, held_out, standard,
    implementations or trained_implementations (see :data:`VARIANTS`). ``by_fault``: the same per recorded fault name."""
    s, evidences = _select(library, split, variants)
    faults = [str(r.get("fault", "")) for r in s.rows]
    rubric = rubric_rankings(s.X, s.feature_names)
    out: dict[str, Any] = {"split": split, "variants": variants,
                           "rubric": scores(rubric, s.labels),
                           "by_fault": {"rubric": by_fault(rubric, s.labels, faults)}}  # fmt: skip
    if model_dir is not None:
        from dataclasses import asdict

        from rapt.diagnose.classifier import DiagnosisModel
        from rapt.diagnose.combine import DEFAULT_COMBINE

        model = DiagnosisModel.load(model_dir)
        out["model"] = scores(model_rankings(model, s.X, s.feature_names), s.labels)
        if evidences is not None:
            cfg = combine_cfg or DEFAULT_COMBINE
            ranked, ds = combined_rankings(combination_inputs(model, s, evidences), cfg)
            out["combined"] = scores(ranked, s.labels)
            out["combination"] = {"config": asdict(cfg), **combination_summary(ds, s.labels)}
            out["by_fault"]["combined"] = by_fault(ranked, s.labels, faults)
        out["by_fault"]["model"] = by_fault(model_rankings(model, s.X, s.feature_names),
                                            s.labels, faults)  # fmt: skip
    return out


def by_fault(ranked: Sequence[Sequence[str]], truth: Sequence[str],
             faults: Sequence[str]) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Per recorded fault name (a standard fault or a second implementation): its cause, n, top-1
    and top-3 counts."""
    out: dict[str, dict[str, Any]] = {}
    for keys, want, f in zip(ranked, truth, faults, strict=True):
        row = out.setdefault(f, {"cause": want, "n": 0, "top1": 0, "top3": 0})
        row["n"] += 1
        row["top1"] += keys[0] == want
        row["top3"] += want in keys[:3]
    return dict(sorted(out.items()))


VARIANTS = ("all", "held_out", "standard", "implementations", "trained_implementations")
"""Row selections of a split: every row; the held-out variants of the standard implementations;
the other standard rows; the held-out second implementations; the trainable ones."""


def _select(library, split: str, variants: str):
    """The split(s) and their evidence (or None), restricted to ``variants``."""
    if variants not in VARIANTS:
        from rapt.errors import ConfigError

        raise ConfigError(f"variants={variants!r}; choose {', '.join(VARIANTS)}")
    s, evidences = select_splits(library, split), select_evidence(library, split)
    if evidences is not None and len(evidences) != len(s):
        evidences = None  # a split rebuilt without its evidence
    if variants != "all":
        impl = np.array([is_held_out_implementation(r) for r in s.rows], bool)
        second = np.array([is_second_implementation(r) for r in s.rows], bool)
        held = np.array([is_held_out_variant(r.get("fault_params")) for r in s.rows], bool)
        keep = {"implementations": impl, "trained_implementations": second & ~impl,
                "held_out": held & ~second, "standard": ~held & ~second}[variants]  # fmt: skip
        s = s.subset(keep)
        evidences = None if evidences is None else [e for e, k in zip(evidences, keep) if k]
    return s, evidences


def margin_sweep(library, split: str, model_dir, margins: list[float], min_checks: list[float],
                 variants: str = "all") -> list[dict[str, Any]]:  # fmt: skip
    """Top-1 / top-3 of the combination for every (margin, min_check), and the classifier's and
    the rubric's for reference: the table the defaults are chosen from on a validation split."""
    from rapt.diagnose.classifier import DiagnosisModel
    from rapt.diagnose.combine import CombineConfig
    from rapt.errors import DataError

    s, evidences = _select(library, split, variants)
    if evidences is None:
        raise DataError(f"{library}: split(s) {split!r} stored no evidence; rebuild with "
                        "'rapt diagnose library'")  # fmt: skip
    model = DiagnosisModel.load(model_dir)
    inputs = combination_inputs(model, s, evidences)
    rows = [{"who": "classifier", **_short(scores(model_rankings(model, s.X, s.feature_names),
                                                  s.labels))},
            {"who": "rubric", **_short(scores(rubric_rankings(s.X, s.feature_names), s.labels))}]  # fmt: skip
    for mc in min_checks:
        for m in margins:
            ranked, ds = combined_rankings(inputs, CombineConfig(margin=m, min_check=mc))
            rows.append({"who": "combined", "margin": m, "min_check": mc,
                         **_short(scores(ranked, s.labels)), **combination_summary(ds, s.labels)})  # fmt: skip
    return rows


def _short(res: dict[str, Any]) -> dict[str, Any]:
    return {"n": res["n"], "top1": res["top1"], "top3": res["top3"]}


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


def split_markdown(res: dict[str, Any]) -> str:
    """The Markdown of :func:`evaluate_split`: one section per ranking, then the combination's
    decisions."""
    parts = []
    for who in ("model", "rubric", "combined"):
        if who in res:
            parts.append(f"### {who}: {res['split']} ({res['variants']})\n\n{markdown(res[who])}\n")
    if res.get("variants") in ("implementations", "trained_implementations") and "by_fault" in res:
        parts.append(by_fault_markdown(res["by_fault"]) + "\n")
    if "combination" in res:
        c = res["combination"]
        parts.append(f"combination {c['config']['margin']:g} / {c['config']['min_check']:g} "
                     f"(margin / check weight): the physical check decided {c['decided_by_check']}, "
                     f"changed the first place {c['changed_top1']} times ({c['changed_and_right']} "
                     f"right, {c['changed_overruling_right']} overruling a right classifier; "
                     f"{c['changed_by_cause']})\n")  # fmt: skip
    return "\n".join(parts)


def by_fault_markdown(table: dict[str, dict[str, dict[str, Any]]]) -> str:
    """:func:`evaluate_split`'s ``by_fault`` as one Markdown table: top-1 / top-3 counts per fault
    name for each ranking."""
    who = [w for w in ("model", "rubric", "combined") if w in table]
    lines = ["| fault | cause | n | " + " | ".join(f"{w} top-1 / top-3" for w in who) + " |",
             "|---|---|---|" + "---|" * len(who)]  # fmt: skip
    for f, row in next(iter(table.values())).items():
        cells = [f"{table[w][f]['top1']} / {table[w][f]['top3']}" for w in who]
        lines.append(f"| {f} | {row['cause']} | {row['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_markdown(rows: list[dict[str, Any]]) -> str:
    """The rows of :func:`margin_sweep` as a Markdown table."""
    lines = ["| who | margin | check weight | top-1 | top-3 | changed | right | overruled right |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['who']} | {r.get('margin', '')} | {r.get('min_check', '')} | "
                     f"{r['top1']:.1%} | {r['top3']:.1%} | {r.get('changed_top1', '')} | "
                     f"{r.get('changed_and_right', '')} | {r.get('changed_overruling_right', '')} |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m rapt.diagnose.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("paths", nargs="*", help="CHECKPOINT EPISODES (rubric on an episode file)")
    ap.add_argument("--library", help="fault library directory")
    ap.add_argument("--split", default="test")
    ap.add_argument("--model", help="diagnosis model directory (rapt diagnose train)")
    ap.add_argument("--variants", choices=VARIANTS, default="all")
    ap.add_argument("--table", action="store_true", help="Markdown instead of JSON")
    ap.add_argument("--margin", type=float, help="combination: the rubric's lead to decide")
    ap.add_argument("--min-check", type=float, help="combination: the direct checks' weight")
    ap.add_argument("--sweep", action="store_true",
                    help="score the combination over a grid of margins and check weights")
    a = ap.parse_args(argv)
    if a.library and a.sweep:
        if not a.model:
            ap.error("--sweep needs --model")
        rows = margin_sweep(a.library, a.split, a.model, [0, 0.5, 1, 1.5, 2, 3, 4, 5, 6, 8],
                            [3.0, 4.0, 5.0, 6.0], a.variants)  # fmt: skip
        print(json.dumps(rows, indent=1) if not a.table else sweep_markdown(rows))
        return
    if a.library:
        cfg = None
        if a.margin is not None or a.min_check is not None:
            from dataclasses import replace

            from rapt.diagnose.combine import DEFAULT_COMBINE

            cfg = replace(DEFAULT_COMBINE, **{k: v for k, v in (("margin", a.margin),
                          ("min_check", a.min_check)) if v is not None})  # fmt: skip
        res = evaluate_split(a.library, a.split, a.model, a.variants, cfg)
        print(split_markdown(res) if a.table else json.dumps(res, indent=1))
        return
    if len(a.paths) != 2:
        ap.error("give --library LIB, or CHECKPOINT EPISODES")
    from rapt.checkpoint import Checkpoint
    from rapt.data.episodes import Episodes

    res = offline_accuracy(Checkpoint.load(a.paths[0]), Episodes.load(a.paths[1]))
    print(markdown(res) if a.table else json.dumps(res, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
