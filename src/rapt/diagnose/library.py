"""A labelled fault library: detected faulted episodes, their evidence features and fault labels.

A library is a directory of splits. Each split is built from one or more episode files (e.g.
``rapt sim collect --faults all`` with its own seeds) and a calibrated monitor::

    LIBRARY/
      <split>.split.json      its sources, detection counts, saliency settings, build time
      <split>.features.npz    X (N, F) float32, feature_names, labels (taxonomy keys)
      <split>.episodes.jsonl  per row: source file, episode index, fault, onset, detection step,
                              the recorded fault parameters (for held-out variants; never features)
      <split>.evidence.jsonl.gz  the evidence package of each row, so that new features can be
                              computed (:func:`refeaturize`) without recomputing the saliency

Only episodes the monitor detects at or after the fault onset enter (the alarm a diagnosis would
be asked to explain); the others are counted in ``library.json``. Labels come from the recorded
fault category (:data:`rapt.diagnose.taxonomy.SIM_FAULT_TO_CAUSE`).
"""

from __future__ import annotations

import gzip
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rapt.channels import ChannelSchema
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.diagnose.features import evidence_features
from rapt.diagnose.taxonomy import SIM_FAULT_TO_CAUSE
from rapt.errors import DataError
from rapt.explain.evidence import build_evidence, detect
from rapt.explain.saliency import SaliencyConfig

LIBRARY_SALIENCY = SaliencyConfig(n_steps=16)
"""Saliency for library building: 16 integration steps instead of 50. On two G1 walks the relative
completeness error was 1.6e-5 and 5e-7 (50 steps: 1e-10) with the same top dimensions; the time
per walk (0.8-0.9 s with 16 steps, 0.8-1.7 s with 50, on a shared 2-core machine) is mostly the
rest of the pass, so the saving is modest."""


@dataclass
class Split:
    """The rows of one split."""

    X: np.ndarray
    feature_names: list[str]
    labels: list[str]
    rows: list[dict[str, Any]]

    def __len__(self) -> int:
        return len(self.labels)

    def subset(self, keep: Sequence[bool] | np.ndarray) -> Split:
        k = np.asarray(keep, bool)
        return Split(self.X[k], self.feature_names, [lab for lab, m in zip(self.labels, k) if m],
                     [r for r, m in zip(self.rows, k) if m])  # fmt: skip


def episode_rows(
    ckpt: Checkpoint,
    episodes: Episodes,
    channels: ChannelSchema | None = None,
    cfg: SaliencyConfig | None = None,
    progress: Callable[[str], None] | None = None,
    feature_set: str = "v1",
) -> tuple[list[dict[str, float]], list[dict[str, Any]], dict[str, int], list[dict[str, Any]]]:
    """Features (of ``feature_set``, :data:`rapt.diagnose.features.FEATURE_SETS`), row records
    and evidence packages of the detected faulted episodes of one file, plus counts."""
    cfg = cfg or LIBRARY_SALIENCY
    feats, rows, evidences = [], [], []
    counts = {"faulted": 0, "detected_after_onset": 0, "alarm_before_onset": 0, "missed": 0}
    for i in range(len(episodes)):
        ep = episodes[i]
        want = SIM_FAULT_TO_CAUSE.get(ep.fault)
        if want is None:
            continue
        counts["faulted"] += 1
        det = detect(ckpt, episodes, i)
        if det["step"] is None:
            counts["missed"] += 1
            continue
        if det["step"] < ep.onset:
            counts["alarm_before_onset"] += 1
            continue
        counts["detected_after_onset"] += 1
        ev = build_evidence(ckpt, episodes, i, cfg=cfg, keyframe=False, channels=channels,
                            detection=det)  # fmt: skip
        feats.append(evidence_features(ev, feature_set))
        evidences.append(ev)
        meta = ep.meta or {}
        rows.append({
            "source": str(episodes.source), "index": i, "fault": ep.fault, "label": want,
            "onset": int(ep.onset), "detection": int(det["step"]),
            "task": meta.get("task"), "fault_params": meta.get("fault_params"),
        })  # fmt: skip
        if progress is not None:
            progress(f"{episodes.source}[{i}] {ep.fault} -> detected at {det['step']}")
    return feats, rows, counts, evidences


def build_split(
    library: str | os.PathLike,
    split: str,
    ckpt: Checkpoint,
    sources: Sequence[str | os.PathLike],
    channels: ChannelSchema | None = None,
    cfg: SaliencyConfig | None = None,
    progress: Callable[[str], None] | None = None,
    feature_set: str = "v1",
) -> Split:
    """Build (or rebuild) ``split`` of ``library`` from episode files and write it.

    Splits built with different monitors may share a library (e.g. ``train-A-9100`` and
    ``train-B-9100``): ``<split>.split.json`` names the monitor (its objective and the SHA-256 of
    its calibration) so that a split's monitor can be told apart."""
    out = Path(library)
    out.mkdir(parents=True, exist_ok=True)
    feats, rows, evidences, counts, t0 = [], [], [], {}, time.time()
    for src in sources:
        f, r, c, e = episode_rows(ckpt, Episodes.load(src), channels, cfg, progress, feature_set)
        feats += f
        rows += r
        evidences += e
        counts = {k: counts.get(k, 0) + v for k, v in c.items()}
    names = list(feats[0]) if feats else []
    X = np.array([[row.get(n, np.nan) for n in names] for row in feats], np.float32)
    split_rows = Split(X.reshape(len(rows), len(names)), names, [r["label"] for r in rows], rows)
    save_split(out, split, split_rows, {
        "sources": [str(s) for s in sources], "counts": counts, "rows": len(rows),
        "seconds": round(time.time() - t0, 1), "saliency": asdict(cfg or LIBRARY_SALIENCY),
        "monitor_dims": len(ckpt.dim_names), "monitor": monitor_identity(ckpt),
        "feature_set": feature_set,
    })  # fmt: skip
    with gzip.open(out / f"{split}.evidence.jsonl.gz", "wt") as fh:
        for ev in evidences:
            fh.write(json.dumps(_jsonable(ev)) + "\n")
    return split_rows


def monitor_identity(ckpt: Checkpoint) -> dict[str, Any]:
    """Which monitor built a split: its objective and the SHA-256 of its calibration (two
    monitors, or two calibrations of one, differ in it)."""
    import hashlib

    cal = ckpt.require_calibration()
    digest = hashlib.sha256(json.dumps(_jsonable(cal.to_dict()), sort_keys=True).encode()).hexdigest()
    return {"objective": ckpt.model.objective, "calibration_sha256": digest[:16]}


def refeaturize(library: str | os.PathLike, split: str, feature_set: str = "v1") -> Split:
    """Recompute a split's features (of ``feature_set``) from its stored evidence (after the
    features changed)."""
    p = Path(library) / f"{split}.evidence.jsonl.gz"
    if not p.exists():
        raise DataError(f"{p}: no stored evidence for split {split!r}; rebuild it with "
                        "'rapt diagnose library'")  # fmt: skip
    with gzip.open(p, "rt") as fh:
        feats = [evidence_features(json.loads(line), feature_set) for line in fh if line.strip()]
    old = load_split(library, split)
    names = list(feats[0]) if feats else []
    X = np.array([[f.get(n, np.nan) for n in names] for f in feats], np.float32)
    new = Split(X.reshape(len(feats), len(names)), names, old.labels, old.rows)
    info_file = Path(library) / f"{split}.split.json"
    info = json.loads(info_file.read_text()) if info_file.exists() else None
    if info is not None:
        info["feature_set"] = feature_set
    save_split(library, split, new, info)
    return new


def load_evidence(library: str | os.PathLike, split: str) -> list[dict[str, Any]] | None:
    """The stored evidence packages of a split, in row order (None when the split has none)."""
    p = Path(library) / f"{split}.evidence.jsonl.gz"
    if not p.exists():
        return None
    with gzip.open(p, "rt") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def _jsonable(x: Any) -> Any:
    """The evidence with numpy scalars as Python numbers (non-finite as None)."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def save_split(library: str | os.PathLike, name: str, split: Split,
               info: dict[str, Any] | None = None) -> None:
    """Write one split (features, row records, and ``info`` as ``<name>.split.json``)."""
    out = Path(library)
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / f"{name}.features.npz", X=split.X, feature_names=np.array(split.feature_names),
             labels=np.array(split.labels))  # fmt: skip
    with open(out / f"{name}.episodes.jsonl", "w") as fh:
        for r in split.rows:
            fh.write(json.dumps(r) + "\n")
    (out / f"{name}.split.json").write_text(json.dumps(info or {"rows": len(split)}, indent=2))


def library_info(library: str | os.PathLike) -> dict[str, Any]:
    """Every split of a library directory with its sources and detection counts."""
    return {p.name.split(".")[0]: json.loads(p.read_text())
            for p in sorted(Path(library).glob("*.split.json"))}  # fmt: skip


def concat(splits: Sequence[Split]) -> Split:
    """One split from several (features aligned by name; a feature one part lacks is NaN)."""
    names: list[str] = []
    for s in splits:
        names += [n for n in s.feature_names if n not in names]
    X = np.concatenate([align(s, names) for s in splits]) if splits else np.zeros((0, 0), np.float32)
    return Split(X, names, [lab for s in splits for lab in s.labels],
                 [r for s in splits for r in s.rows])  # fmt: skip


def load_split(library: str | os.PathLike, split: str) -> Split:
    """Read one split of a library directory."""
    p = Path(library) / f"{split}.features.npz"
    if not p.exists():
        known = sorted(f.name.split(".")[0] for f in Path(library).glob("*.features.npz"))
        raise DataError(f"{p}: no split {split!r} in {library}; known: {', '.join(known) or 'none'}"
                        " (build it with 'rapt diagnose library')")  # fmt: skip
    with np.load(p, allow_pickle=False) as z:
        X, names, labels = z["X"], [str(n) for n in z["feature_names"]], [str(s) for s in z["labels"]]
    rows_file = Path(library) / f"{split}.episodes.jsonl"
    rows = [json.loads(line) for line in rows_file.read_text().splitlines() if line.strip()]
    return Split(X.astype(np.float32), names, labels, rows)


def align(split: Split, names: Sequence[str]) -> np.ndarray:
    """The split's features in the column order ``names`` (NaN for a feature it lacks)."""
    idx = {n: j for j, n in enumerate(split.feature_names)}
    cols = [split.X[:, idx[n]] if n in idx else np.full(len(split), np.nan, np.float32) for n in names]
    return np.stack(cols, 1) if cols else np.zeros((len(split), 0), np.float32)
