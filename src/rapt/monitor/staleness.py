"""Stale and frozen input: a channel unchanged for longer than it ever was in nominal data.

A frozen sensor (a dead driver, a stuck bus, a repeated message) often keeps a plausible value, so
the model gates may be slow to notice. The guard measures, on nominal calibration data, the longest
run of steps over which each channel kept exactly the same value (up to ``atol``), and at run time
flags a channel whose current run is longer than that maximum times ``margin`` plus
``extra_steps``. It also flags a step whose timestamp did not advance.

Run counter per channel (one stream)::

    obs[t]      1.0  1.0  1.0  2.0  2.0
    run[j]       0    1    2    0    1     steps unchanged since the value last changed
    flagged     run[j] > limit_[j]

Channels that never changed within a whole calibration episode (constant by design) have no
limit: they are never flagged.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rapt.data.episodes import Episodes
from rapt.errors import ConfigError, NotFittedError

FORMAT_VERSION = 1


def longest_unchanged_run(x: np.ndarray, atol: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel longest run of unchanged steps in one episode.

    Args:
        x: (T, D) observations.
        atol: two consecutive values closer than this count as unchanged.

    Returns:
        runs (D,) int64: the most consecutive steps equal to their predecessor;
        whole (D,) bool: the channel never changed in this episode (only when T > 1).
    """
    x = np.asarray(x, dtype=np.float64)
    t, d = x.shape
    if t < 2:
        return np.zeros(d, np.int64), np.zeros(d, bool)
    same = np.abs(np.diff(x, axis=0)) <= atol  # (T-1, D); NaN compares False: a change
    runs = np.zeros(d, np.int64)
    cur = np.zeros(d, np.int64)
    for row in same:
        cur = np.where(row, cur + 1, 0)
        np.maximum(runs, cur, out=runs)
    return runs, same.all(axis=0)


class StalenessGuard:
    """Flags frozen channels and non-advancing timestamps in one stream of observations.

    Use: ``guard = StalenessGuard().fit(nominal)``, then per step ``reason = guard.step(obs, ts)``
    (``None`` when fine) and ``guard.reset()`` at every new episode.

    Args:
        margin: a channel is frozen once unchanged for more than ``margin * max_run_ + extra_steps``.
        extra_steps: added to the limit so channels that never repeated in calibration are not
            flagged on their first repeat.
        atol: consecutive values closer than this count as unchanged (0: exactly equal).
    """

    def __init__(self, margin: float = 1.5, extra_steps: int = 2, atol: float = 0.0) -> None:
        if not (math.isfinite(margin) and margin >= 1.0):
            raise ConfigError(f"StalenessGuard.margin={margin!r} must be a finite number >= 1")
        if int(extra_steps) != extra_steps or extra_steps < 0:
            raise ConfigError(f"StalenessGuard.extra_steps={extra_steps!r} must be an integer >= 0")
        if not (math.isfinite(atol) and atol >= 0.0):
            raise ConfigError(f"StalenessGuard.atol={atol!r} must be a finite number >= 0")
        self.margin = float(margin)
        self.extra_steps = int(extra_steps)
        self.atol = float(atol)
        self.frozen = np.zeros(0, bool)
        """(D,) channels flagged at the last step."""

    # ------------------------------------------------------------------ fitting
    def fit(self, episodes: Episodes) -> StalenessGuard:
        """Measure each channel's longest unchanged run on nominal ``episodes``; returns self."""
        d = episodes.obs_dim
        runs = np.zeros(d, np.int64)
        exempt = np.zeros(d, bool)
        for o in episodes.obs:
            r, whole = longest_unchanged_run(o, self.atol)
            np.maximum(runs, r, out=runs)
            exempt |= whole
        self._set(list(episodes.dim_names), runs, exempt)
        return self

    def _set(self, dim_names: list[str], runs: np.ndarray, exempt: np.ndarray) -> None:
        self.dim_names_ = dim_names
        self.max_run_ = runs
        self.exempt_ = exempt
        limit = np.ceil(self.margin * runs).astype(np.int64) + self.extra_steps
        self.limit_ = np.where(exempt, np.iinfo(np.int64).max, limit)
        d = len(dim_names)
        self._run = np.zeros(d, np.int64)
        self._prev = np.zeros(d, np.float64)
        self._diff = np.zeros(d, np.float64)
        self._same = np.zeros(d, bool)
        self.frozen = np.zeros(d, bool)
        self._has_prev = False
        self._last_ts: float | None = None

    def _check_fitted(self) -> None:
        if not hasattr(self, "limit_"):
            raise NotFittedError("StalenessGuard is not fitted: call fit(nominal_episodes) first")

    # ------------------------------------------------------------------ streaming
    def reset(self) -> None:
        """Start a new episode: forget the previous value and timestamp."""
        self._check_fitted()
        self._run[:] = 0
        self.frozen[:] = False
        self._has_prev = False
        self._last_ts = None

    def step(self, obs: Any, timestamp: float | None = None) -> str | None:
        """Check one observation (D,) and its timestamp (seconds); the reason, or None if fine.

        Never raises once fitted. Observations of the wrong shape or with NaN/Inf are skipped (the
        monitor flags them itself) and leave the run counters as they were.
        """
        self._check_fitted()
        reason = self._check_timestamp(timestamp)
        try:
            x = np.asarray(obs, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            return reason
        if x.shape != self._prev.shape or not np.isfinite(x).all():
            return reason
        if self._has_prev:
            np.subtract(x, self._prev, out=self._diff)
            np.abs(self._diff, out=self._diff)
            np.less_equal(self._diff, self.atol, out=self._same)
            self._run += 1
            self._run *= self._same  # a change restarts the run at 0
        self._prev[:] = x
        self._has_prev = True
        np.greater(self._run, self.limit_, out=self.frozen)
        if reason is None and self.frozen.any():
            idx = np.flatnonzero(self.frozen)
            j = int(idx[0])
            more = f" (and {len(idx) - 1} more)" if len(idx) > 1 else ""
            reason = (
                f"frozen input: channel {self.dim_names_[j]!r} unchanged for {int(self._run[j])} "
                f"steps, longer than its nominal maximum {int(self.max_run_[j])} "
                f"(limit {int(self.limit_[j])}){more}"
            )
        return reason

    def _check_timestamp(self, timestamp: float | None) -> str | None:
        if timestamp is None:
            return None
        try:
            ts = float(timestamp)
        except (TypeError, ValueError, OverflowError):
            return f"stale input: timestamp {timestamp!r} is not a number"
        if not math.isfinite(ts):
            return f"stale input: timestamp {ts!r} is not finite"
        last, self._last_ts = self._last_ts, ts
        if last is not None and ts <= last:
            return f"stale input: timestamp {ts!r} did not advance (previous {last!r})"
        return None

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable fitted state (for calibration.json)."""
        self._check_fitted()
        return {
            "version": FORMAT_VERSION,
            "margin": self.margin,
            "extra_steps": self.extra_steps,
            "atol": self.atol,
            "dim_names": list(self.dim_names_),
            "max_run": [int(r) for r in self.max_run_],
            "exempt": [bool(e) for e in self.exempt_],
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> StalenessGuard:
        """Rebuild a fitted guard; raises ConfigError naming the bad field."""
        if not isinstance(d, dict) or d.get("version") != FORMAT_VERSION:
            got = d.get("version") if isinstance(d, dict) else type(d).__name__
            raise ConfigError(
                f"staleness guard: version {got!r} is not supported (expected {FORMAT_VERSION}); "
                "refit it with StalenessGuard().fit(nominal)"
            )
        try:
            guard = StalenessGuard(d["margin"], d["extra_steps"], d["atol"])
            names = [str(n) for n in d["dim_names"]]
            runs = np.asarray(d["max_run"], dtype=np.int64)
            exempt = np.asarray(d["exempt"], dtype=bool)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"staleness guard: bad or missing field ({exc!r})") from exc
        if runs.shape != (len(names),) or exempt.shape != (len(names),) or (runs < 0).any():
            raise ConfigError(
                f"staleness guard: max_run {runs.shape} and exempt {exempt.shape} must be "
                f"non-negative with one entry per dim_name ({len(names)})"
            )
        guard._set(names, runs, exempt)
        return guard
