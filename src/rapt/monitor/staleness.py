"""Stale and frozen input: a channel unchanged for longer than it ever was in nominal data.

A frozen sensor (a dead driver, a stuck bus, a repeated message) often keeps a plausible value, so
the model gates may be slow to notice. The guard measures, on nominal calibration data, the longest
run of steps over which each channel kept exactly the same value (up to ``atol``), and at run time
flags a channel whose current run is longer than that maximum times ``margin`` plus
``extra_steps``. It also flags a step whose timestamp did not advance.

Run counter per channel (one stream)::

    obs[t]      1.0  1.0  1.0  2.0  2.0
    run[j]       0    1    2    0    1     steps unchanged since the value last changed
    over        run[j] > limit_[j]

A robot lying still is not a frozen sensor. What tells them apart is the channel's nominal
behaviour, measured by ``fit``:

* a **noisy** channel (an IMU axis, a float reading with sensor noise) never repeated a value
  for long in nominal data and does not come back to the values it had (its changes give new
  values): bit-identical repeats beyond its limit are a frozen sensor, alone;
* a **steady** channel (encoder counts, a rounded CSV column, a velocity that reads exactly 0 at
  rest, a held command) did hold still or moved between recurring levels: holding still is
  normal for it, so beyond its limit it is flagged only while most of the other steady channels
  are moving (spread over more than a few of their nominal quanta, the smallest change they
  made in nominal data: one joint stuck while the robot moves), or when no noisy channel exists
  to tell rest from a frozen input and every channel is frozen at once.

A still robot keeps its noisy channels changing (sensor noise) and its steady channels still
together: nothing is flagged. A frozen stream repeats bit-identical values on its noisy channels.

Channels that never changed within a whole calibration episode (constant by design) have no
limit: they are never flagged.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rapt.data.episodes import Episodes
from rapt.errors import ConfigError, NotFittedError

FORMAT_VERSION = 2
"""Version 1 (no ``noisy``) still loads: every channel is then treated as noisy, as it was."""
STEADY_RUN = 10
"""A channel that held a value for more steps than this in nominal data is steady."""
STEADY_RECURRENCE = 0.5
"""A channel whose nominal values come back (share of changes to a value seen before) above
this is steady (quantised)."""
MOVING_WINDOW = 10
"""Steps over which a steady channel's spread tells motion from rest."""
MOVING_QUANTA = 3.0
"""A steady channel whose values spread over more than this many of its nominal quanta (its
smallest nominal change) within :data:`MOVING_WINDOW` steps is moving; sensor noise at rest
flips it by one or two."""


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


def quantum(x: np.ndarray, atol: float = 0.0) -> np.ndarray:
    """Per channel (D,): its smallest typical change (5th percentile of the non-zero steps)."""
    d = np.abs(np.diff(np.asarray(x, dtype=np.float64), axis=0))
    out = np.zeros(d.shape[1])
    for j in range(d.shape[1]):
        v = d[:, j][np.isfinite(d[:, j]) & (d[:, j] > atol)]
        out[j] = float(np.percentile(v, 5)) if v.size else 0.0
    return out


def recurrence(x: np.ndarray, atol: float = 0.0) -> np.ndarray:
    """Per channel (D,): the share of value changes that return to a value seen before.

    Near 0 for a continuous noisy reading (each change gives a new value); high for encoder
    counts, rounded logs or a signal moving between a few levels.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros(x.shape[1])
    changed = np.vstack([np.ones((1, x.shape[1]), bool), np.abs(np.diff(x, axis=0)) > atol])
    out = np.zeros(x.shape[1])
    for j in range(x.shape[1]):
        v = x[changed[:, j], j]
        v = v[np.isfinite(v)]
        out[j] = 1.0 - np.unique(v).size / v.size if v.size > 1 else 0.0
    return out


class StalenessGuard:
    """Flags frozen channels and non-advancing timestamps in one stream of observations.

    Use: ``guard = StalenessGuard().fit(nominal)``, then per step ``reason = guard.step(obs, ts)``
    (``None`` when fine) and ``guard.reset()`` at every new episode. For N robots at once,
    ``guard.for_streams(N)`` and per step ``reasons = guard.step_batch(obs)`` with ``obs`` (N, D)
    (no timestamps), ``reset(mask)`` per environment.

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
        self._n = 1
        self._frozen = np.zeros((1, 0), bool)

    # ------------------------------------------------------------------ fitting
    def fit(self, episodes: Episodes) -> StalenessGuard:
        """Measure each channel's longest unchanged run on nominal ``episodes``, and whether it
        is noisy or steady (module docstring); returns self."""
        d = episodes.obs_dim
        runs = np.zeros(d, np.int64)
        exempt = np.zeros(d, bool)
        for o in episodes.obs:
            r, whole = longest_unchanged_run(o, self.atol)
            np.maximum(runs, r, out=runs)
            exempt |= whole
        allx = np.concatenate(list(episodes.obs)) if len(episodes) else np.zeros((0, d))
        rec = recurrence(allx, self.atol)
        noisy = (runs <= STEADY_RUN) & (rec <= STEADY_RECURRENCE)
        steps = [quantum(o, self.atol) for o in episodes.obs if o.shape[0] > 1]
        q = np.min(np.where(np.stack(steps) > 0, np.stack(steps), np.inf), axis=0) if steps else 0
        self._set(list(episodes.dim_names), runs, exempt, noisy, np.where(np.isfinite(q), q, 0))
        return self

    def _set(
        self,
        dim_names: list[str],
        runs: np.ndarray,
        exempt: np.ndarray,
        noisy: np.ndarray | None = None,
        quanta: np.ndarray | None = None,
    ) -> None:
        self.dim_names_ = dim_names
        self.max_run_ = runs
        self.exempt_ = exempt
        self.noisy_ = np.ones(len(dim_names), bool) if noisy is None else np.asarray(noisy, bool)
        """(D,) channels whose bit-identical repeats alone mean a frozen sensor."""
        self._steady = ~self.noisy_ & ~exempt
        self.quantum_ = np.zeros(len(dim_names)) if quanta is None else np.asarray(quanta, float)
        """(D,) each channel's smallest typical nominal change (its resolution)."""
        limit = np.ceil(self.margin * runs).astype(np.int64) + self.extra_steps
        self.limit_ = np.where(exempt, np.iinfo(np.int64).max, limit)
        self._alloc(1)
        self._last_ts: float | None = None

    def _alloc(self, n: int) -> None:
        """Per-stream state for ``n`` streams, all reset."""
        d = len(self.dim_names_)
        self._n = n
        self._run = np.zeros((n, d), np.int64)
        self._prev = np.zeros((n, d), np.float64)
        self._hist = np.zeros((MOVING_WINDOW, n, d))
        self._n_hist = np.zeros(n, np.int64)
        self._has_prev = np.zeros(n, bool)
        self._frozen = np.zeros((n, d), bool)
        self._all = np.ones(n, bool)
        self._rows = np.arange(n)
        self._kernel = None

    def use_kernel(self) -> None:
        """Step one stream with the compiled guard of the fused backend
        (:mod:`rapt.monitor.fused.staleness`, needs numba); the flags are the same."""
        if self._n != 1:
            raise ConfigError("use_kernel(): the compiled guard streams one robot; a guard from "
                              "for_streams(n) steps with numpy")
        from rapt.monitor.fused.staleness import guard_step, warm_up

        warm_up()
        self._kernel = guard_step

    def for_streams(self, n: int) -> StalenessGuard:
        """A copy of this fitted guard that streams ``n`` robots at once (:meth:`step_batch`)."""
        self._check_fitted()
        if int(n) != n or n < 1:
            raise ConfigError(f"StalenessGuard.for_streams(n={n!r}): n must be an integer >= 1")
        guard = StalenessGuard.from_dict(self.to_dict())
        guard._alloc(int(n))
        return guard

    @property
    def frozen(self) -> np.ndarray:
        """Channels flagged at the last step: (D,) for one stream, (N, D) for :meth:`for_streams`."""
        return self._frozen[0] if self._n == 1 else self._frozen

    def _check_fitted(self) -> None:
        if not hasattr(self, "limit_"):
            raise NotFittedError("StalenessGuard is not fitted: call fit(nominal_episodes) first")

    # ------------------------------------------------------------------ streaming
    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start a new episode (every stream, or those where ``mask`` (N,) is True): forget the
        previous value and timestamp."""
        self._check_fitted()
        sel = slice(None) if mask is None else np.asarray(mask, bool)
        self._run[sel] = 0
        self._n_hist[sel] = 0
        self._frozen[sel] = False
        self._has_prev[sel] = False
        self._last_ts = None

    def step(self, obs: Any, timestamp: float | None = None) -> str | None:
        """Check one observation (D,) and its timestamp (seconds); the reason, or None if fine.

        Never raises once fitted. Observations of the wrong shape or with NaN/Inf are skipped (the
        monitor flags them itself) and leave the run counters as they were.
        """
        self._check_fitted()
        if self._n != 1:
            raise ConfigError(f"step() streams one robot; this guard streams {self._n}: use "
                              "step_batch(obs) with obs (N, D)")
        reason = self._check_timestamp(timestamp)
        try:
            x = np.asarray(obs, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            return reason
        if x.shape != (len(self.dim_names_),) or not np.isfinite(x).all():
            return reason
        frozen = self._advance(x[None], self._all)[0]
        return reason or frozen

    def step_batch(self, obs: np.ndarray, active: np.ndarray | None = None) -> list[str | None]:
        """Check one observation of every stream, ``obs`` (N, D) finite; rows where ``active``
        (N,) is False (bad input the monitor flags itself) are skipped and keep their counters.
        The reason per stream, or None where fine. Timestamps are :meth:`step`'s alone."""
        self._check_fitted()
        x = np.asarray(obs, dtype=np.float64).reshape(self._n, len(self.dim_names_))
        act = np.isfinite(x).all(axis=1)
        if active is not None:
            act &= np.asarray(active, bool)
        return self._advance(x, act)

    def _advance(self, x: np.ndarray, act: np.ndarray) -> list[str | None]:
        """One step of the streams in ``act`` (N,): run counters, recent history, flags."""
        if self._kernel is not None and act is self._all:
            n = self._kernel(x[0], self._prev[0], self._run[0], self._hist[:, 0], self._n_hist,
                             self._has_prev, self.limit_, self.noisy_, self._steady, self.exempt_,
                             self.quantum_, self.atol, MOVING_QUANTA, self._frozen[0])  # fmt: skip
            return [None] if n == 0 else self._reasons(self._frozen, act)
        same = np.abs(x - self._prev) <= self.atol
        if act is self._all or act.all():  # the usual step: every stream has a reading
            if self._n == 1:  # one robot (the Monitor): scalar bookkeeping
                if not self._has_prev[0]:
                    same[:] = False  # a first reading starts at run 0
                    self._has_prev[0] = True
                k = int(self._n_hist[0])
                if k == 0:
                    self._hist[:, 0] = x[0]  # a new episode: its history is its first value
                self._hist[k % MOVING_WINDOW, 0] = x[0]
                self._n_hist[0] = k + 1
            else:
                same &= self._has_prev[:, None]
                self._has_prev[:] = True
                self._record(x, self._rows)
            self._run += 1
            self._run *= same  # a change restarts the run at 0
            self._prev[:] = x
        else:
            has = self._has_prev & act
            self._run = np.where(has[:, None], (self._run + 1) * same, self._run)
            self._prev[act] = x[act]
            self._has_prev |= act
            self._record(x, np.flatnonzero(act))
        over = self._run > self.limit_
        frozen = over & (self.noisy_ | self._steady_frozen(over))
        if act is self._all:
            self._frozen[:] = frozen
        else:
            self._frozen[act] = frozen[act]
        return self._reasons(frozen, act)

    def _reasons(self, frozen: np.ndarray, act: np.ndarray) -> list[str | None]:
        out: list[str | None] = [None] * self._n
        if not frozen.any():
            return out
        for i in np.flatnonzero(act & frozen.any(axis=1)):
            idx = np.flatnonzero(frozen[i])
            j = int(idx[0])
            more = f" (and {len(idx) - 1} more)" if len(idx) > 1 else ""
            out[i] = (
                f"frozen input: channel {self.dim_names_[j]!r} unchanged for {int(self._run[i, j])} "
                f"steps, longer than its nominal maximum {int(self.max_run_[j])} "
                f"(limit {int(self.limit_[j])}){more}"
            )
        return out

    def _record(self, x: np.ndarray, rows: np.ndarray) -> None:
        """Write the readings of ``rows`` into the recent history (a new episode's first reading
        fills its whole window)."""
        first = rows[self._n_hist[rows] == 0]
        if first.size:
            self._hist[:, first] = x[first]
        self._hist[self._n_hist[rows] % MOVING_WINDOW, rows] = x[rows]
        self._n_hist[rows] += 1

    def flags(self, obs: np.ndarray) -> np.ndarray:
        """(T,) bool: the steps of one whole episode ``obs`` (T, D) this guard flags, streamed
        from a reset as the monitor would (no timestamps)."""
        self.reset()
        return np.array([self.step(x) is not None for x in np.asarray(obs)], dtype=bool)

    def _steady_frozen(self, over: np.ndarray) -> np.ndarray:
        """(N, D): which steady channels past their limit count as frozen (module docstring)."""
        cand = over & self._steady
        if not cand.any():
            return cand
        others = int(self._steady.sum()) - 1
        spread = self._hist.max(axis=0) - self._hist.min(axis=0)
        moving = np.sum(self._steady & (spread > MOVING_QUANTA * self.quantum_), axis=1)
        rest_moves = (others > 0) & (moving > 0.5 * others)  # the rest moves, this one not
        # nothing noisy to tell rest from a frozen input, and all of it froze
        all_froze = (not (self.noisy_ & ~self.exempt_).any()) & over[:, ~self.exempt_].all(axis=1)
        return cand & (rest_moves | all_froze)[:, None]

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
            "noisy": [bool(e) for e in self.noisy_],
            "quantum": [float(q) for q in self.quantum_],
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> StalenessGuard:
        """Rebuild a fitted guard; raises ConfigError naming the bad field."""
        if not isinstance(d, dict) or d.get("version") not in (1, FORMAT_VERSION):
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
            noisy = None if d.get("noisy") is None else np.asarray(d["noisy"], dtype=bool)
            quanta = None if d.get("quantum") is None else np.asarray(d["quantum"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"staleness guard: bad or missing field ({exc!r})") from exc
        if runs.shape != (len(names),) or exempt.shape != (len(names),) or (runs < 0).any():
            raise ConfigError(
                f"staleness guard: max_run {runs.shape} and exempt {exempt.shape} must be "
                f"non-negative with one entry per dim_name ({len(names)})"
            )
        for key, arr in (("noisy", noisy), ("quantum", quanta)):
            if arr is not None and arr.shape != (len(names),):
                raise ConfigError(
                    f"staleness guard: {key} {arr.shape} must have one entry per dim_name "
                    f"({len(names)})"
                )
        guard._set(names, runs, exempt, noisy, quanta)
        return guard
