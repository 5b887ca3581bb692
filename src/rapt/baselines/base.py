"""The contract every baseline detector follows, and the pieces they share.

A detector is fitted on nominal training episodes and then scores episodes step by step:

* ``fit(train, val=None, seed=0)`` trains on ``train`` (nominal episodes only); the same seed
  gives the same model and the same scores.
* ``score(episodes)`` returns one float64 ``(T_i,)`` array per episode, finite, higher = more
  anomalous. Scores are **causal**: the score at step ``t`` depends only on ``obs[:t+1]`` of
  that episode. Windowed detectors see the last ``W`` steps; at steps with less history the
  window is padded by repeating the episode's first observation, exactly as the stream does.
* ``stream()`` returns a fresh per-robot :class:`StreamScorer` (``reset()``, ``step(obs,
  action) -> float``) that reproduces ``score()`` step by step; it is what per-step inference
  latency is measured on, so it keeps preallocated buffers and does no work beyond the model.

Every detector normalises observations with :class:`rapt.data.Normalizer` fitted on the training
episodes (the same floor RAPT uses). The baselines model observations only: actions are
accepted by the stream and ignored (on the G1 the previous action is part of the observation).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from rapt.data.episodes import Episodes
from rapt.data.normalize import Normalizer
from rapt.errors import ConfigError, DataError, NotFittedError


@runtime_checkable
class StreamScorer(Protocol):
    """Per-robot streaming scorer: one call per control step, state kept between calls."""

    def reset(self) -> None:
        """Forget the history (a new episode starts at the next step)."""

    def step(self, obs: np.ndarray, action: np.ndarray | None = None) -> float:
        """Score of the newest observation ``obs`` (D,), equal to ``score()`` at that step."""


@runtime_checkable
class Detector(Protocol):
    """A baseline anomaly detector behind one fit/score contract (see the module docstring)."""

    name: str

    def fit(self, train: Episodes, val: Episodes | None = None, seed: int = 0) -> Detector: ...

    def score(self, episodes: Episodes) -> list[np.ndarray]: ...

    def stream(self) -> StreamScorer: ...


def check_config(cfg: Any, **rules: tuple[float, str]) -> None:
    """Raise :class:`ConfigError` for the first ``field`` whose value is below its minimum.

    ``rules`` maps a field name to ``(minimum, hint)``.
    """
    for key, (low, hint) in rules.items():
        value = getattr(cfg, key)
        if value < low:
            raise ConfigError(f"{type(cfg).__name__}.{key}={value!r}; must be >= {low} ({hint})")


class BaseDetector:
    """Shared plumbing: input checks, the normaliser, the not-fitted guard, the fit history.

    Fitted attributes end in ``_`` and are set only by ``fit`` (the scikit-learn / PyOD idiom):
    ``norm_`` (the :class:`Normalizer`), ``dim_names_``, ``history_`` (``train_loss`` per update,
    ``val_score_mean`` with validation data) and the detector's model, listed in
    ``_fitted_attrs``. Before ``fit`` they do not exist, and ``score``/``stream`` raise
    :class:`NotFittedError`.
    """

    name = "base"
    _fitted_attrs: tuple[str, ...] = ("norm_", "net_")
    """Attributes ``fit`` sets; all present means fitted."""

    norm_: Normalizer
    dim_names_: list[str]
    history_: dict[str, list[float]]

    def __init__(self) -> None:
        pass

    # ------------------------------------------------------------------ checks
    def _prepare_fit(self, train: Episodes) -> list[np.ndarray]:
        """Validate nominal training data, fit the normaliser, return normalised episodes."""
        if not isinstance(train, Episodes):
            raise DataError(
                f"{self.name}.fit: train must be rapt.data.Episodes, got {type(train).__name__}"
            )
        train.check_finite()
        if int(train.labels.sum()):
            raise DataError(
                f"{self.name}.fit: {train.source} has {int(train.labels.sum())} anomalous episodes; "
                "baselines train on nominal episodes only (pass train.nominal())"
            )
        self.norm_ = Normalizer.fit(train.obs)
        self.dim_names_ = list(train.dim_names)
        return [self.norm_(o) for o in train.obs]

    def _record_fit(self, losses: list[float], val: Episodes | None) -> None:
        """The fit history (call last in ``fit``, once the model's attributes are set)."""
        self.history_ = {"train_loss": losses}
        if val is not None:
            self.history_["val_score_mean"] = [float(np.mean(np.concatenate(self.score(val))))]

    @property
    def is_fitted(self) -> bool:
        return all(a in vars(self) for a in self._fitted_attrs)

    def _require_fitted(self, what: str) -> Normalizer:
        if not self.is_fitted:
            raise NotFittedError(
                f"{self.name} is not fitted: call fit() first, e.g. "
                f"make_detector({self.name!r}).fit(nominal_train), before {what}()"
            )
        return self.norm_

    def _normalised(self, episodes: Episodes) -> list[np.ndarray]:
        norm = self._require_fitted("score")
        if not isinstance(episodes, Episodes):
            raise DataError(
                f"{self.name}.score: expected rapt.data.Episodes, got {type(episodes).__name__}"
            )
        if episodes.obs_dim != norm.dim:
            raise DataError(
                f"{self.name}.score: {episodes.source} has D={episodes.obs_dim} but the detector was "
                f"fitted on D={norm.dim}; score episodes with the training layout"
            )
        return [norm(o) for o in episodes.obs]

    def __repr__(self) -> str:
        state = "fitted" if self.is_fitted else "not fitted"
        return f"{type(self).__name__}({getattr(self, 'config', None)!r}, {state})"


# ---------------------------------------------------------------------- windows
def causal_windows(z: np.ndarray, window: int) -> np.ndarray:
    """(T, window, D) read-only view: row t holds steps t-window+1 .. t, oldest first.

    Steps before the episode start are the first observation repeated (as the stream pads).
    """
    padded = np.concatenate([np.repeat(z[:1], window - 1, axis=0), z], axis=0)
    return np.lib.stride_tricks.sliding_window_view(padded, window, axis=0).transpose(0, 2, 1)


class WindowPool:
    """Random causal training windows drawn uniformly over all steps of normalised episodes.

    Each episode is stored once with ``window - 1`` copies of its first row in front, so the
    window ending at any step (early steps padded, as when scoring) is one slice.
    """

    def __init__(self, z: list[np.ndarray], window: int) -> None:
        pad = window - 1
        self.window = window
        self.data = np.concatenate([np.concatenate([np.repeat(e[:1], pad, 0), e]) for e in z])
        lengths = np.array([len(e) for e in z])
        starts = np.concatenate([[0], np.cumsum(lengths + pad)[:-1]])
        # window ending at step t of episode i starts at row starts[i] + t of the padded data
        self.first_rows = np.concatenate([s + np.arange(n) for s, n in zip(starts, lengths)])
        self._offsets = np.arange(window)

    @property
    def n_windows(self) -> int:
        return int(self.first_rows.shape[0])

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, window, D) float32 windows, steps drawn uniformly with replacement."""
        rows = self.first_rows[rng.integers(0, self.n_windows, size=n)]
        return self.data[rows[:, None] + self._offsets]


class WindowBuffer:
    """Preallocated ring of the last ``window`` normalised observations for a stream.

    The buffer holds every row twice (at ``i`` and ``i + window``), so the current window is
    always one contiguous slice ``[head + 1, head + 1 + window)``: no copy, no allocation.
    """

    def __init__(self, window: int, dim: int) -> None:
        self.window = window
        self.buf = np.zeros((2 * window, dim), np.float32)
        self.head = window - 1
        self.empty = True

    def reset(self) -> None:
        self.empty = True
        self.head = self.window - 1

    def push(self, z: np.ndarray) -> int:
        """Store ``z`` (D,) as the newest row; return the first row of the current window."""
        w = self.window
        if self.empty:
            self.buf[:] = z
            self.empty = False
            self.head = w - 1
            return w
        self.head = (self.head + 1) % w
        self.buf[self.head] = z
        self.buf[self.head + w] = z
        return self.head + 1


class ObsNormalizer:
    """Streaming ``Normalizer`` into a preallocated float32 buffer (same arithmetic)."""

    def __init__(self, norm: Normalizer) -> None:
        self.mean, self.std = norm.mean, norm.std
        self.out = np.zeros(norm.dim, np.float32)
        self._raw = np.zeros(norm.dim, np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self._raw[:] = obs  # the cast to float32 that Episodes applies
        np.subtract(self._raw, self.mean, out=self.out)
        np.divide(self.out, self.std, out=self.out)
        return self.out


def split_like(flat: np.ndarray, lengths: np.ndarray) -> list[np.ndarray]:
    """Cut a concatenated (sum T_i,) score vector back into float64 per-episode arrays."""
    cuts = np.cumsum(lengths)[:-1]
    return [np.ascontiguousarray(s, dtype=np.float64) for s in np.split(flat, cuts)]
