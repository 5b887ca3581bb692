"""Put timestamped streams on the monitor's clock; split at gaps instead of interpolating.

At each monitor tick ``t_k = t_0 + k * dt`` every source takes its latest message at or before
``t_k`` (zero-order hold, the value the robot had at that instant). Where two consecutive messages
of a source are more than ``max_gap`` apart (or the source has ended), the ticks strictly between
them are a *gap*: they are not scored, the monitor resets after them, and the gap is reported
with the topics that went silent. Runs of good ticks become segments
(episodes), so no value is ever invented across a gap::

    lowstate  |||||||||||||      ||||||||||
    action    | | | | | | |      | | | | |
    ticks     ^ ^ ^ ^ ^ ^ ^ x x x ^ ^ ^ ^ ^
              segment 0     gap   segment 1
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rapt.data.episodes import Episodes
from rapt.errors import DataError
from rapt.robot_io.extract import Stream
from rapt.robot_io.mapping import Mapping

NS = 1_000_000_000


@dataclass
class Gap:
    """Ticks that could not be scored."""

    start_s: float
    """Seconds from the first tick."""
    end_s: float
    sources: list[str]
    """The topics that were silent."""

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass
class Resampled:
    """A log on the monitor clock: segments become episodes, ``tick_ns`` their tick times."""

    episodes: Episodes
    tick_ns: list[np.ndarray]
    """(T_i,) int64 log time of every step of segment i."""
    gaps: list[Gap] = field(default_factory=list)
    dropped_short: int = 0
    """Segments shorter than ``min_segment_steps`` that were dropped."""
    span_s: float = 0.0
    """Seconds from the first to the last tick."""
    t0_ns: int = 0
    """Log time of the first tick; gap times count from here."""

    def summary(self) -> dict:
        return {
            "segments": len(self.tick_ns),
            "steps": int(self.episodes.n_steps),
            "scored_seconds": float(self.episodes.n_steps * self.episodes.dt),
            "span_seconds": self.span_s,
            "gaps": len(self.gaps),
            "gap_seconds": float(sum(g.duration_s for g in self.gaps)),
            "dropped_short_segments": self.dropped_short,
            "gap_list": [
                {"start_s": g.start_s, "end_s": g.end_s, "sources": g.sources}
                for g in self.gaps[:50]
            ],
        }


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def resample(
    streams: list[Stream],
    mapping: Mapping,
    dt: float,
    source: str = "<log>",
    order: tuple[list[str], list[str] | None] | None = None,
) -> Resampled:
    """Sample ``streams`` every ``dt`` seconds; ``order`` gives (dim_names, action_names) to emit."""
    if not dt > 0:
        raise DataError(f"{source}: monitor period dt={dt}; must be > 0")
    dt_ns = int(round(dt * NS))
    max_gap_ns = int(round((mapping.max_gap_ms / 1000 if mapping.max_gap_ms else 2 * dt) * NS))
    for s in streams:
        if s.times.size == 0:
            raise DataError(f"{source}: no messages for {s.source.where} (topic {s.source.topic})")
    t0 = max(int(s.times[0]) for s in streams)
    t1 = max(int(s.times[-1]) for s in streams)
    n = (t1 - t0) // dt_ns + 1
    ticks = t0 + dt_ns * np.arange(n, dtype=np.int64)
    sampled, stale = [], []
    for s in streams:
        idx = np.searchsorted(s.times, ticks, side="right") - 1
        prev = s.times[np.maximum(idx, 0)]
        nxt_i = np.minimum(idx + 1, s.times.size - 1)
        # the interval (prev, next] the tick falls in must be no longer than max_gap
        open_end = (idx + 1 >= s.times.size) | (s.times[nxt_i] - prev > max_gap_ns)
        stale.append((idx < 0) | ((ticks > prev) & open_end))
        sampled.append(s.values[np.maximum(idx, 0)])
    stale_arr = np.stack(stale)  # (S, n)
    good = ~stale_arr.any(axis=0)
    gaps = [
        Gap(
            float((ticks[a] - t0) / NS),
            float((ticks[b - 1] - t0 + dt_ns) / NS),
            sorted(
                {streams[j].source.topic for j in np.flatnonzero(stale_arr[:, a:b].any(axis=1))}
            ),
        )
        for a, b in _runs(~good)
    ]
    n_obs = len(mapping.observation)
    names = mapping.dim_names
    anames = mapping.action_names
    want_obs, want_act = order if order is not None else (names, anames or None)
    o_idx = [names.index(x) for x in want_obs]
    a_idx = [anames.index(x) for x in want_act] if want_act else None
    obs, act, tick_list, dropped = [], [], [], 0
    for a, b in _runs(good):
        if b - a < mapping.min_segment_steps:
            dropped += 1
            continue
        parts = []
        for s, v in zip(streams, sampled, strict=True):
            seg = v[a:b]
            if s.source.lag:
                seg = np.concatenate(
                    [
                        np.zeros((min(s.source.lag, b - a), seg.shape[1])),
                        seg[: max(0, b - a - s.source.lag)],
                    ]
                )
            parts.append(seg)
        o = np.concatenate(parts[:n_obs], axis=1)[:, o_idx]
        obs.append(o.astype(np.float32))
        if a_idx is not None:
            act.append(np.concatenate(parts[n_obs:], axis=1)[:, a_idx].astype(np.float32))
        tick_list.append(ticks[a:b])
    if not obs:
        raise DataError(
            f"{source}: no run of at least {mapping.min_segment_steps} steps without a "
            f"gap ({len(gaps)} gaps over {(t1 - t0) / NS:.1f} s); check the topics' "
            "rates or raise max_gap_ms in the mapping"
        )
    eps = Episodes(
        obs=obs,
        dim_names=list(want_obs),
        actions=act or None,
        action_names=list(want_act) if act else None,
        dt=dt,
        source=source,
        meta=[
            {"log": source, "segment": i, "start_s": float((t[0] - t0) / NS)}
            for i, t in enumerate(tick_list)
        ],
    )
    return Resampled(eps, tick_list, gaps, dropped, float((t1 - t0) / NS), t0)
