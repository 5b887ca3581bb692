"""RAPT itself behind the baselines' :class:`~rapt.baselines.base.Detector` contract.

``RaptDetector(config).fit(train, val, seed)`` trains the network (:func:`rapt.train.trainer.
train_model`) on nominal episodes; ``score(episodes)`` gives one float64 ``(T_i,)`` array per
episode, the mean over dimensions of the per-dimension NLL (the input of RAPT's global gate;
higher = more anomalous); ``stream()`` reproduces it step by step with the deploy runtime. The
same contract suite runs over RAPT and the baselines (tests/baselines/test_contract.py).

RAPT decides with its own per-dimension gates, not with the shared score gate: :meth:`traces`
returns the per-dimension traces those gates are fitted on (:func:`rapt.calibrate.gates.
fit_calibration`) and :meth:`monitor` the streaming :class:`~rapt.monitor.Monitor` for a fitted
calibration. The benchmark (:mod:`rapt.bench.detectors`) uses both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from rapt.baselines.base import check_config
from rapt.data.episodes import Episodes
from rapt.errors import ConfigError, DataError, NotFittedError


@dataclass(frozen=True)
class RaptDetectorConfig:
    """How RAPT is trained as a detector (the benchmark's budget by default)."""

    objective: Literal["forward_dynamics", "reconstruction"] = "forward_dynamics"
    """``forward_dynamics`` (needs actions) or ``reconstruction``."""
    preset: str = "cpu"
    """Network size: ``paper``, ``cpu`` or ``tiny`` (:data:`rapt.model.config.PRESETS`)."""
    max_updates: int = 2000
    """Optimiser updates (upper bound; early stopping may end sooner)."""
    eval_every: int = 100
    """Updates between validation passes."""
    patience: int = 6
    """Validation passes without improvement before stopping."""
    val_fraction: float = 0.15
    """Share of the training episodes held out for validation when ``fit`` gets no ``val``."""

    def __post_init__(self) -> None:
        from rapt.model.config import OBJECTIVES, PRESETS

        if self.objective not in OBJECTIVES:
            raise ConfigError(f"RaptDetectorConfig.objective={self.objective!r}; choose one of {OBJECTIVES}")
        if self.preset not in PRESETS:
            raise ConfigError(f"RaptDetectorConfig.preset={self.preset!r}; choose one of {', '.join(PRESETS)}")
        check_config(self, max_updates=(1, "updates"), eval_every=(1, "updates"),
                     patience=(1, "validation passes"), val_fraction=(0.0, "fraction"))  # fmt: skip
        if not self.val_fraction < 1:
            raise ConfigError(f"RaptDetectorConfig.val_fraction={self.val_fraction}; must be in [0, 1)")

    @classmethod
    def quick(cls, **overrides) -> RaptDetectorConfig:
        return cls(**{"preset": "tiny", "max_updates": 150, **overrides})


class RaptDetector:
    """RAPT as a :class:`~rapt.baselines.base.Detector`; see the module docstring.

    Fitted (set only by ``fit``): ``checkpoint_`` (the trained, uncalibrated
    :class:`~rapt.checkpoint.Checkpoint`), ``dim_names_`` and ``history_`` (validation NLL per
    pass).
    """

    name = "rapt"
    config_class = RaptDetectorConfig

    def __init__(self, config: RaptDetectorConfig | None = None) -> None:
        self.config = config or RaptDetectorConfig()

    @property
    def is_fitted(self) -> bool:
        return "checkpoint_" in vars(self)

    def fit(self, train: Episodes, val: Episodes | None = None, seed: int = 0) -> RaptDetector:
        """Train on nominal ``train`` (``val`` for early stopping; split from ``train`` if None)."""
        from rapt.model import preset
        from rapt.train.config import TrainConfig
        from rapt.train.trainer import train_model

        cfg = self.config
        if not isinstance(train, Episodes):
            raise DataError(f"rapt.fit: train must be rapt.data.Episodes, got {type(train).__name__}")
        if int(train.labels.sum()):
            raise DataError(
                f"rapt.fit: {train.source} has {int(train.labels.sum())} anomalous episodes; RAPT "
                "trains on nominal episodes only (pass train.nominal())"
            )
        if val is None:  # hold out a val_fraction of the episodes for early stopping
            if len(train) < 2:
                raise DataError(f"rapt.fit: {train.source} has {len(train)} episode(s); need 2 to "
                                "hold one out for validation, or pass val")  # fmt: skip
            perm = np.random.default_rng(seed).permutation(len(train))
            n_val = min(len(train) - 1, max(1, round(cfg.val_fraction * len(train))))
            train, val = train.select(np.sort(perm[n_val:])), train.select(np.sort(perm[:n_val]))
        model = preset(cfg.preset, train.obs_dim, train.action_dim, objective=cfg.objective)
        tcfg = TrainConfig(max_updates=cfg.max_updates, eval_every=cfg.eval_every,
                           patience=cfg.patience, seed=seed)  # fmt: skip
        ckpt = train_model(train, val, model, tcfg, progress=False)
        self.checkpoint_ = ckpt
        self.dim_names_ = list(ckpt.dim_names)
        self.history_ = {"val_nll": [float(h["val_nll"]) for h in ckpt.history if "val_nll" in h]}
        return self

    def _require_fitted(self, what: str):
        if not self.is_fitted:
            raise NotFittedError(
                f"rapt is not fitted: call fit() first, e.g. RaptDetector().fit(nominal_train), "
                f"before {what}()"
            )
        return self.checkpoint_

    def traces(self, episodes: Episodes) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per-dimension traces (scores (T, D), obs (T, D), valid (T,)) that RAPT's gates read."""
        from rapt.monitor.scorer import Scorer

        ckpt = self._require_fitted("score")
        if not isinstance(episodes, Episodes):
            raise DataError(f"rapt.score: expected rapt.data.Episodes, got {type(episodes).__name__}")
        if episodes.obs_dim != ckpt.model.obs_dim:
            raise DataError(
                f"rapt.score: {episodes.source} has D={episodes.obs_dim} but the detector was "
                f"fitted on D={ckpt.model.obs_dim}; score episodes with the training layout"
            )
        return Scorer(ckpt).score_episodes(episodes)

    def score(self, episodes: Episodes) -> list[np.ndarray]:
        """Mean per-dimension NLL per step, one float64 (T_i,) array per episode."""
        return [s.mean(axis=1, dtype=np.float64) for s, _, _ in self.traces(episodes)]

    def stream(self) -> RaptStream:
        from rapt.monitor.scorer import Scorer

        return RaptStream(Scorer(self._require_fitted("stream")))

    def monitor(self, calibration):
        """The streaming :class:`~rapt.monitor.Monitor` of this model with ``calibration``."""
        from rapt.monitor.monitor import BatchMonitor, Monitor
        from rapt.monitor.scorer import Scorer

        return Monitor(BatchMonitor(Scorer(self._require_fitted("monitor")), calibration))

    def __repr__(self) -> str:
        return f"RaptDetector({self.config!r}, {'fitted' if self.is_fitted else 'not fitted'})"


class RaptStream:
    """Per-robot RAPT score: the deploy runtime's scorer stepped on one stream."""

    def __init__(self, scorer) -> None:
        self._scorer = scorer
        self._state = scorer.init_state(1)
        self._obs = np.zeros((1, scorer.obs_dim), np.float32)
        adims = scorer.cfg.action_dim if scorer.dynamics else 0
        self._act = np.zeros((1, adims), np.float32) if adims else None

    def reset(self) -> None:
        self._state.reset()

    def step(self, obs: np.ndarray, action: np.ndarray | None = None) -> float:
        self._obs[0] = obs  # the cast to float32 that Episodes applies
        if self._act is not None:
            self._act[0] = action
        scores, _, _ = self._scorer.step(self._obs, self._act, self._state)
        return float(scores[0].mean(dtype=np.float64))
