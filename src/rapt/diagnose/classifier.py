"""The learned diagnosis: gradient-boosted trees over evidence features, trained on a fault library.

A model directory, versioned and verified like a checkpoint; loading never unpickles::

    MODEL/
      model.json      format version, classes (taxonomy keys), feature names, temperature,
                      per-feature reference statistics and per-class profiles (for reasons),
                      what it was trained on
      trees.skops     the scikit-learn HistGradientBoostingClassifier in skops' safe format;
                      only the types in TRUSTED_TYPES are accepted when it is read
      manifest.json   SHA-256 of both files, checked before either is read

Probabilities are the trees' class probabilities with one temperature fitted on the validation
split (the log-loss minimum), so they rank and roughly calibrate. Each ranked cause keeps the
features that pulled it up most: those where this episode deviates from the whole library the
way that cause's training episodes typically do.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rapt._atomic import atomic_path
from rapt._deps import require
from rapt.errors import CheckpointError, ConfigError

FORMAT = "rapt.diagnosis-model/1"
FILES = ("model.json", "trees.skops")
TRUSTED_TYPES = ("sklearn.ensemble._hist_gradient_boosting.predictor.TreePredictor",)
"""Types skops may rebuild beyond its own safe defaults (numpy arrays, builtins, the estimator)."""


@dataclass(frozen=True)
class TrainConfig:
    """How the trees are grown (scikit-learn ``HistGradientBoostingClassifier``)."""

    max_iter: int = 60
    """Boosting rounds (each adds one tree per class)."""
    learning_rate: float = 0.15
    """Shrinkage per round."""
    max_leaf_nodes: int = 15
    """Leaves per tree."""
    min_samples_leaf: int = 10
    """Fewest training episodes in a leaf."""
    l2_regularization: float = 5.0
    """L2 penalty on leaf values."""
    balanced: bool = True
    """Weight episodes so that every cause counts equally."""
    seed: int = 0
    """Random seed of the trees' subsampling."""

    def __post_init__(self) -> None:
        for name in ("max_iter", "max_leaf_nodes", "min_samples_leaf"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)}; must be >= 1")
        if not 0.0 < self.learning_rate <= 1.0:
            raise ConfigError(f"learning_rate={self.learning_rate}; must be in (0, 1], e.g. 0.08")


@dataclass
class DiagnosisModel:
    """Trained trees plus what is needed to explain their ranking."""

    estimator: Any
    classes: list[str]
    feature_names: list[str]
    temperature: float = 1.0
    centre: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(F,) median of each feature over the training library."""
    spread: np.ndarray = field(default_factory=lambda: np.ones(0))
    """(F,) interquartile range (>= a small floor) of each feature."""
    profiles: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """(C, F) median standardised feature of each class's training episodes."""
    info: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ predicting
    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(N, C) class probabilities for (N, F) features (NaN allowed), columns as ``classes``."""
        X = np.asarray(X, np.float32)
        p = np.clip(self.estimator.predict_proba(X), 1e-12, 1.0)
        logit = np.log(p) / self.temperature
        logit -= logit.max(axis=1, keepdims=True)
        e = np.exp(logit)
        return e / e.sum(axis=1, keepdims=True)

    def features_of(self, features: dict[str, float]) -> np.ndarray:
        """(F,) in the model's order; a feature the model knows but ``features`` lacks is NaN
        (a :class:`rapt.diagnose.features.FeatureRow` also answers from its other sets, so a
        model trained on any feature set ranks from ``evidence_features(evidence)``)."""
        extra = getattr(features, "extra", {})
        return np.array([features[n] if n in features else extra.get(n, math.nan)
                         for n in self.feature_names], np.float32)  # fmt: skip

    def reasons(self, x: np.ndarray, cls: int, k: int = 3) -> list[str]:
        """The ``k`` features that point most at class ``cls``: this episode's standardised
        deviation from the library times the class's typical deviation, largest first."""
        z = (x - self.centre) / self.spread
        prof = self.profiles[cls]
        score = np.where(np.isfinite(z) & np.isfinite(prof), np.clip(z, -5, 5) * prof, -np.inf)
        out = []
        for j in np.argsort(-score)[:k]:
            if not np.isfinite(score[j]) or score[j] <= 0:
                break
            typical = self.centre[j] + prof[j] * self.spread[j]
            out.append(f"{self.feature_names[j]} = {x[j]:.3g} (typical of this cause "
                       f"{typical:.3g}, library median {self.centre[j]:.3g})")  # fmt: skip
        return out

    def rank(self, features: dict[str, float], top: int = 3) -> list[tuple[str, float, list[str]]]:
        """(taxonomy key, probability, reasons) of the ``top`` most probable causes."""
        x = self.features_of(features)
        p = self.predict_proba(x[None])[0]
        order = np.argsort(-p)[:top]
        return [(self.classes[c], float(p[c]), self.reasons(x, int(c))) for c in order]

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> Path:
        """Write the model directory atomically, with its SHA-256 manifest."""
        sio = require("skops.io", extra="train", purpose="saving a diagnosis model")
        path = Path(path)
        meta = {
            "format": FORMAT,
            "classes": self.classes,
            "feature_names": self.feature_names,
            "temperature": self.temperature,
            "centre": _floats(self.centre),
            "spread": _floats(self.spread),
            "profiles": [_floats(r) for r in self.profiles],
            "info": self.info,
        }
        with atomic_path(path, is_dir=True) as tmp:
            (tmp / "model.json").write_text(json.dumps(meta, indent=1))
            import zipfile

            sio.dump(self.estimator, tmp / "trees.skops", compression=zipfile.ZIP_DEFLATED,
                     compresslevel=9)  # fmt: skip
            files = {f: _sha256(tmp / f) for f in FILES}
            (tmp / "manifest.json").write_text(json.dumps({"format": FORMAT, "files": files}, indent=2))
        return path

    @staticmethod
    def load(path: str | os.PathLike) -> DiagnosisModel:
        """Read and verify a model directory; any mismatch names the file and the fix."""
        path = Path(path)
        if not (path / "manifest.json").exists():
            raise CheckpointError(f"{path}: no manifest.json; pass a directory written by "
                                  "'rapt diagnose train'")  # fmt: skip
        try:
            manifest = json.loads((path / "manifest.json").read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CheckpointError(f"{path / 'manifest.json'}: not valid JSON ({exc})") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise CheckpointError(f"{path}: diagnosis model format {manifest.get('format')!r} "
                                  f"is not {FORMAT!r}; retrain with 'rapt diagnose train'")  # fmt: skip
        listed = manifest.get("files", {})
        for name in FILES:
            f = path / name
            if name not in listed or not f.exists():
                raise CheckpointError(f"{f}: missing or not listed in manifest.json")
            if _sha256(f) != listed[name]:
                raise CheckpointError(f"{f}: SHA-256 does not match manifest.json: the file was "
                                      "modified or corrupted; restore or retrain the model")  # fmt: skip
        sio = require("skops.io", extra="train", purpose="the learned diagnosis")
        untrusted = sio.get_untrusted_types(file=path / "trees.skops")
        refused = sorted(set(untrusted) - set(TRUSTED_TYPES))
        if refused:
            raise CheckpointError(f"{path / 'trees.skops'}: holds types {refused} that a diagnosis "
                                  "model never contains; refusing to load it")  # fmt: skip
        est = sio.load(path / "trees.skops", trusted=list(untrusted))
        meta = json.loads((path / "model.json").read_text())
        return DiagnosisModel(
            estimator=est,
            classes=list(meta["classes"]),
            feature_names=list(meta["feature_names"]),
            temperature=float(meta["temperature"]),
            centre=_array(meta["centre"]),
            spread=_array(meta["spread"]),
            profiles=np.array([_array(r) for r in meta["profiles"]]),
            info=meta.get("info", {}),
        )


def fit(
    X: np.ndarray,
    y: list[str],
    feature_names: list[str],
    X_val: np.ndarray | None = None,
    y_val: list[str] | None = None,
    cfg: TrainConfig | None = None,
    info: dict[str, Any] | None = None,
) -> DiagnosisModel:
    """Train on (N, F) features and taxonomy keys; the temperature is fitted on the validation
    split when one is given (else 1)."""
    cfg = cfg or TrainConfig()
    sk = require("sklearn.ensemble", extra="train", purpose="training a diagnosis model")
    X = np.array(X, np.float32)
    X[:, np.isnan(X).all(axis=0)] = 0.0  # a feature never computed (its check never ran) is constant
    classes = sorted(set(y))
    if len(classes) < 2:
        raise ConfigError(f"the library holds {len(classes)} cause(s); need at least 2 to train")
    yi = np.array([classes.index(c) for c in y])
    counts = np.bincount(yi, minlength=len(classes))
    weight = (len(yi) / (len(classes) * counts))[yi] if cfg.balanced else None
    est = sk.HistGradientBoostingClassifier(
        max_iter=cfg.max_iter, learning_rate=cfg.learning_rate, max_leaf_nodes=cfg.max_leaf_nodes,
        min_samples_leaf=cfg.min_samples_leaf, l2_regularization=cfg.l2_regularization,
        early_stopping=False, random_state=cfg.seed,
    )  # fmt: skip
    est.fit(X, yi, sample_weight=weight)
    with np.errstate(all="ignore"):
        centre = np.nanmedian(X, axis=0)
        q75, q25 = np.nanpercentile(X, 75, axis=0), np.nanpercentile(X, 25, axis=0)
    centre = np.nan_to_num(centre)
    spread = np.maximum(np.nan_to_num(q75 - q25), 1e-3 + 0.05 * np.abs(centre))
    z = (X - centre) / spread
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a class whose feature never ran: NaN -> 0
        profiles = np.stack([np.nanmedian(z[yi == c], axis=0) for c in range(len(classes))])
    model = DiagnosisModel(est, classes, list(feature_names), 1.0, centre, spread,
                           np.nan_to_num(profiles), dict(info or {}))  # fmt: skip
    model.info["train_config"] = cfg.__dict__
    model.info["train_counts"] = {c: int(n) for c, n in zip(classes, counts, strict=True)}
    if X_val is not None and y_val is not None and len(y_val):
        model.temperature = _fit_temperature(model, np.asarray(X_val, np.float32), list(y_val))
    return model


def _fit_temperature(model: DiagnosisModel, X: np.ndarray, y: list[str]) -> float:
    """The temperature in [0.5, 10] with the lowest validation log-loss (known classes only)."""
    keep = [i for i, c in enumerate(y) if c in model.classes]
    if not keep:
        return 1.0
    yi = np.array([model.classes.index(y[i]) for i in keep])
    logp = np.log(np.clip(model.estimator.predict_proba(X[keep]), 1e-12, 1.0))
    best, best_t = math.inf, 1.0
    for t in np.exp(np.linspace(np.log(0.5), np.log(10.0), 40)):
        lg = logp / t
        lg = lg - np.log(np.exp(lg - lg.max(1, keepdims=True)).sum(1, keepdims=True)) - lg.max(1, keepdims=True)
        loss = -float(lg[np.arange(len(yi)), yi].mean())
        if loss < best:
            best, best_t = loss, float(t)
    return best_t


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _floats(a: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(a, np.float64)]


def _array(values: list[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], np.float64)
