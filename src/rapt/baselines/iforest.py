"""Isolation Forest (Liu et al. 2008) on per-step features.

Features at step t: the normalised observation z_t and its first difference z_t - z_{t-1}
(zero at the first step, where the history is padded with the first observation). The forest is
scikit-learn's ``IsolationForest``; the score is ``-score_samples`` (higher = more anomalous).

``score()`` uses scikit-learn. The stream walks the same fitted trees itself (all trees at once,
one numpy step per tree level), which gives the identical score without scikit-learn's per-call
overhead; a test checks the two agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rapt.baselines.base import BaseDetector, ObsNormalizer, check_config, split_like
from rapt.data.episodes import Episodes


@dataclass(frozen=True)
class IForestConfig:
    """Isolation Forest budget.

    Full: 100 trees (the original paper's t = 100) of 256 samples each, drawn from 50,000
    training steps sampled uniformly. Quick: 50 trees from 10,000 steps.
    """

    n_estimators: int = 100
    """Number of isolation trees."""
    max_samples: int = 256
    """Training steps per tree (the original paper's psi = 256)."""
    max_fit_steps: int = 50_000
    """Training steps sampled (uniformly, without replacement) to grow the forest from."""
    use_diff: bool = True
    """Append the first difference z_t - z_{t-1} to the features."""
    score_chunk: int = 65_536
    """Steps scored per scikit-learn call."""

    def __post_init__(self) -> None:
        check_config(
            self,
            n_estimators=(1, "number of trees"),
            max_samples=(2, "samples per tree"),
            max_fit_steps=(2, "training steps"),
            score_chunk=(1, "steps per call"),
        )

    @classmethod
    def quick(cls) -> IForestConfig:
        return cls(n_estimators=50, max_fit_steps=10_000)


def _features(z: np.ndarray, use_diff: bool) -> np.ndarray:
    if not use_diff:
        return z
    diff = np.empty_like(z)
    diff[0] = 0.0
    np.subtract(z[1:], z[:-1], out=diff[1:])
    return np.concatenate([z, diff], axis=1)


class _PackedForest:
    """All trees of a fitted ``IsolationForest`` as flat arrays, for one-sample traversal.

    Leaves point to themselves (and compare feature 0 against +inf), so ``depth`` steps from the
    roots land every tree on its leaf; the leaf value is scikit-learn's path length (node depth
    + average path length of the leaf's samples - 1).
    """

    def __init__(self, forest) -> None:
        from sklearn.ensemble._iforest import _average_path_length

        lefts, rights, feats, thrs, values, roots = [], [], [], [], [], []
        offset, depth = 0, 0
        for tree, cols in zip(forest.estimators_, forest.estimators_features_):
            t = tree.tree_
            n = t.node_count
            leaf = t.children_left == -1
            idx = np.arange(n)
            lefts.append(np.where(leaf, idx, t.children_left) + offset)
            rights.append(np.where(leaf, idx, t.children_right) + offset)
            feats.append(np.where(leaf, 0, np.asarray(cols)[np.maximum(t.feature, 0)]))
            thrs.append(np.where(leaf, np.inf, t.threshold))
            values.append(t.compute_node_depths() + _average_path_length(t.n_node_samples) - 1.0)
            roots.append(offset)
            offset += n
            depth = max(depth, int(t.max_depth))
        self.left = np.concatenate(lefts).astype(np.intp)
        self.right = np.concatenate(rights).astype(np.intp)
        self.feature = np.concatenate(feats).astype(np.intp)
        self.threshold = np.concatenate(thrs).astype(np.float64)
        self.value = np.concatenate(values).astype(np.float64)
        self.roots = np.asarray(roots, np.intp)
        self.depth = depth
        n_trees = len(roots)
        self.denominator = float(n_trees * _average_path_length([forest.max_samples_])[0])
        # preallocated per-step work arrays
        self._node = np.empty(n_trees, np.intp)
        self._f = np.empty(n_trees, np.intp)
        self._x = np.empty(n_trees, np.float32)
        self._t = np.empty(n_trees, np.float64)
        self._go = np.empty(n_trees, bool)
        self._l = np.empty(n_trees, np.intp)
        self._v = np.empty(n_trees, np.float64)

    def score(self, x: np.ndarray) -> float:
        """-score_samples of one float32 feature vector (the anomaly score 2^(-E[h]/c))."""
        node = self._node
        node[:] = self.roots
        for _ in range(self.depth):
            np.take(self.feature, node, out=self._f, mode="clip")
            np.take(x, self._f, out=self._x, mode="clip")
            np.take(self.threshold, node, out=self._t, mode="clip")
            np.less_equal(self._x, self._t, out=self._go)
            np.take(self.left, node, out=self._l, mode="clip")
            np.take(self.right, node, out=node, mode="clip")
            np.copyto(node, self._l, where=self._go)
        np.take(self.value, node, out=self._v, mode="clip")
        if self.denominator == 0.0:
            return 1.0
        return float(2.0 ** (-self._v.sum() / self.denominator))


class IForestDetector(BaseDetector):
    """Isolation Forest over [z_t, z_t - z_{t-1}]; see the module docstring."""

    name = "iforest"
    config_class = IForestConfig
    _fitted_attrs = ("norm_", "forest_", "packed_")

    def __init__(self, config: IForestConfig | None = None) -> None:
        super().__init__()
        self.config = config or IForestConfig()

    def fit(self, train: Episodes, val: Episodes | None = None, seed: int = 0) -> IForestDetector:
        from sklearn.ensemble import IsolationForest

        cfg = self.config
        z = self._prepare_fit(train)
        feats = np.concatenate([_features(e, cfg.use_diff) for e in z])
        rng = np.random.default_rng(seed)
        if feats.shape[0] > cfg.max_fit_steps:
            feats = feats[np.sort(rng.choice(feats.shape[0], cfg.max_fit_steps, replace=False))]
        forest = IsolationForest(
            n_estimators=cfg.n_estimators,
            max_samples=min(cfg.max_samples, feats.shape[0]),
            random_state=int(rng.integers(2**31 - 1)),
            n_jobs=1,
        )
        forest.fit(feats)
        self.forest_ = forest
        self.packed_ = _PackedForest(forest)
        self.history_ = {}
        return self

    def score(self, episodes: Episodes) -> list[np.ndarray]:
        z = self._normalised(episodes)
        out = np.empty(sum(len(e) for e in z), np.float64)
        pending: list[np.ndarray] = []
        done = queued = 0

        def flush() -> None:
            nonlocal done, queued
            if pending:
                feats = np.concatenate(pending)
                out[done : done + len(feats)] = -self.forest_.score_samples(feats)
                done, queued = done + len(feats), 0
                pending.clear()

        for e in z:  # a few large scikit-learn calls: each call has ~20 ms of overhead
            pending.append(_features(e, self.config.use_diff))
            queued += len(e)
            if queued >= self.config.score_chunk:
                flush()
        flush()
        return split_like(out, episodes.lengths)

    def stream(self) -> IForestStream:
        norm = self._require_fitted("stream")
        return IForestStream(norm, self.packed_, self.config.use_diff)


class IForestStream:
    """Per-robot Isolation Forest scorer: features in a preallocated buffer, trees walked in numpy."""

    def __init__(self, norm, packed: _PackedForest, use_diff: bool) -> None:
        self._norm = ObsNormalizer(norm)
        self._forest = packed
        d = norm.dim
        self._d, self._use_diff = d, use_diff
        self._feat = np.zeros(2 * d if use_diff else d, np.float32)
        self._prev = np.zeros(d, np.float32)
        self._started = False

    def reset(self) -> None:
        self._started = False

    def step(self, obs: np.ndarray, action: np.ndarray | None = None) -> float:
        z = self._norm(obs)
        d = self._d
        self._feat[:d] = z
        if self._use_diff:
            if self._started:
                np.subtract(z, self._prev, out=self._feat[d:])
            else:
                self._feat[d:] = 0.0
            self._prev[:] = z
        self._started = True
        return self._forest.score(self._feat)
