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

Scoring starts when every source has spoken and stops at the first source's last message: the
end of the log after one source has stopped is reported as an unscored tail, not as a gap.
``start_s`` / ``end_s`` select a time window in seconds from the log start (the first message on
any mapped topic). For every source the report gives its message rate and the fraction of
ticks that reused a message already used by the previous tick (*duplicated*, when the source is
slower than the monitor or jitters) and of its messages that no tick used (*dropped*).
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
    """Seconds from the log start (the first message on any mapped topic)."""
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
    """Time of the first tick."""
    start_ns: int = 0
    """Log start: the first message on any mapped topic; gap and window times count from here."""
    clocks: dict[str, str] = field(default_factory=dict)
    """Topic -> the clock its times came from (``header.stamp``, ``log``; a CSV log's column)."""
    stamped: dict[str, bool] = field(default_factory=dict)
    """Topic -> whether its messages carry a header stamp (so the other clock could be tried)."""
    sources: dict[str, dict] = field(default_factory=dict)
    """Per source (its mapping entry): topic, rate_hz, duplicated_fraction, dropped_fraction."""
    unscored_head_s: float = 0.0
    """Seconds from the log start (or ``start_s``) until every source had spoken."""
    unscored_tail_s: float = 0.0
    """Seconds of log after the first source's last message (or after ``end_s``)."""
    ended_first: str | None = None
    """The topic whose last message ended scoring."""

    def seconds(self, tick_ns: int | np.ndarray) -> float | np.ndarray:
        """Seconds from the log start of a tick time (ns)."""
        return (np.asarray(tick_ns) - self.start_ns) / NS

    def summary(self) -> dict:
        return {
            "segments": len(self.tick_ns),
            "steps": int(self.episodes.n_steps),
            "scored_seconds": float(self.episodes.n_steps * self.episodes.dt),
            "span_seconds": self.span_s,
            "log_start_ns": int(self.start_ns),
            "first_tick_s": float((self.t0_ns - self.start_ns) / NS),
            "clocks": dict(self.clocks),
            "gaps": len(self.gaps),
            "gap_seconds": float(sum(g.duration_s for g in self.gaps)),
            "dropped_short_segments": self.dropped_short,
            "unscored_head_s": self.unscored_head_s,
            "unscored_tail_s": self.unscored_tail_s,
            "ended_first": self.ended_first,
            "sources": self.sources,
            "gap_list": [
                {"start_s": g.start_s, "end_s": g.end_s, "sources": g.sources} for g in self.gaps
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
    start_s: float | None = None,
    end_s: float | None = None,
) -> Resampled:
    """Sample ``streams`` every ``dt`` seconds; ``order`` gives (dim_names, action_names) to emit.

    ``start_s`` / ``end_s``: the time window to keep, in seconds from the log start.
    """
    if not dt > 0:
        raise DataError(f"{source}: monitor period dt={dt}; must be > 0")
    dt_ns = int(round(dt * NS))
    max_gap_ns = int(round((mapping.max_gap_ms / 1000 if mapping.max_gap_ms else 2 * dt) * NS))
    for s in streams:
        if s.times.size == 0:
            raise DataError(f"{source}: no messages for {s.source.where} (topic {s.source.topic})")
    log_start = min(int(s.times[0]) for s in streams)
    log_end = max(int(s.times[-1]) for s in streams)
    for name, v in (("start", start_s), ("end", end_s)):
        if v is not None and not v >= 0:
            raise DataError(f"--{name} {v}: give seconds from the log start (>= 0)")
    if start_s is not None and end_s is not None and not start_s < end_s:
        raise DataError(f"--start {start_s:g} s is not before --end {end_s:g} s")
    w0 = log_start + (int(round(start_s * NS)) if start_s else 0)
    w1 = log_start + int(round(end_s * NS)) if end_s is not None else log_end
    t0 = max(w0, *(int(s.times[0]) for s in streams))
    first_end = min(streams, key=lambda s: int(s.times[-1]))
    t1 = min(w1, int(first_end.times[-1]))
    if t1 < t0:
        spans = ", ".join(
            f"{s.source.topic} {(s.times[0] - log_start) / NS:.1f}-{(s.times[-1] - log_start) / NS:.1f} s"
            for s in streams
        )
        raise DataError(
            f"{source}: no time when every source has data in the window "
            f"[{(w0 - log_start) / NS:.1f}, {(w1 - log_start) / NS:.1f}] s (seconds from the log "
            f"start; {spans}); widen --start/--end, or set 'clock: log' in the mapping if the "
            "sources' header stamps use different clocks"
        )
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
    usage = {}
    for s in streams:
        idx = np.searchsorted(s.times, ticks[good], side="right") - 1
        in_span = int(np.sum((s.times >= ticks[0]) & (s.times <= ticks[-1])))
        usage[s.source.where] = {
            "topic": s.source.topic,
            "clock": s.clock,
            "rate_hz": float((s.times.size - 1) / max((s.times[-1] - s.times[0]) / NS, 1e-9)),
            "duplicated_fraction": float(np.mean(np.diff(idx) == 0)) if idx.size > 1 else 0.0,
            "dropped_fraction": max(0.0, float(1.0 - np.unique(idx).size / max(in_span, 1))),
        }
    gaps = [
        Gap(
            float((ticks[a] - log_start) / NS),
            float((ticks[b - 1] - log_start + dt_ns) / NS),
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
            {"log": source, "segment": i, "start_s": float((t[0] - log_start) / NS)}
            for i, t in enumerate(tick_list)
        ],
    )
    return Resampled(
        eps,
        tick_list,
        gaps,
        dropped,
        float((t1 - t0) / NS),
        t0,
        start_ns=log_start,
        clocks={s.source.topic: s.clock for s in streams},
        stamped={s.source.topic: s.stamped for s in streams},
        sources=usage,
        unscored_head_s=float((t0 - w0) / NS),
        unscored_tail_s=float((min(w1, log_end) - ticks[-1]) / NS),
        ended_first=first_end.source.topic if t1 < min(w1, log_end) else None,
    )
