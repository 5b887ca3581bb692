"""False alarms per hour, defined once: what an alarm event is, the exact Poisson upper bound on
its rate, and the exposure needed to show a rate.

An **alarm event** is a run of alarmed steps (risk above 1.0); runs closer than
``GateConfig.event_gap_s`` merge into one event, so a flickering alarm counts once. The per-hour
calibration, the log calibration, ``rapt evaluate``, the training report and the benchmark all
count with :func:`count_alarms`, so their rates mean the same thing.

No scipy: the bound is computed from the Poisson distribution function in log space.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

GATES = ("local", "global", "range", "cusum")
"""The gates a streamed episode reports a risk for, in the order ties are decided."""


def gap_steps(event_gap_s: float, dt: float) -> int:
    """Steps between alarms beyond which they are separate events (at least 1)."""
    return max(1, int(round(event_gap_s / dt)))


def event_starts(alarm: np.ndarray, gap: int) -> list[int]:
    """Start steps of alarm events in ``alarm`` (T,) bool: runs merged when at most ``gap``
    steps apart (``gap`` 1: every rising edge starts an event)."""
    idx = np.flatnonzero(alarm)
    if idx.size == 0:
        return []
    return [int(idx[0])] + [int(c) for p, c in zip(idx[:-1], idx[1:]) if c - p > gap]


def count_events(alarm: np.ndarray, gap: int) -> int:
    """Number of alarm events in ``alarm`` (T,) bool (see :func:`event_starts`)."""
    return len(event_starts(alarm, gap))


def deciding_gate(stream: Mapping[str, np.ndarray], t: int) -> str:
    """The gate with the highest risk at step ``t`` of a streamed episode (``staleness`` too,
    where the stream has the staleness guard's flags)."""
    return max((g for g in (*GATES, "staleness") if g in stream), key=lambda g: stream[g][t])


def poisson_upper(count: int, exposure: float, confidence: float = 0.95) -> float:
    """Exact one-sided upper confidence bound on a Poisson rate after ``count`` events in
    ``exposure`` (e.g. hours); inf without exposure. With no event it is
    ``-ln(1 - confidence) / exposure`` (3 / exposure at 95 %)."""
    if exposure <= 0:
        return math.inf
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence={confidence}; must be in (0, 1), e.g. 0.95")
    alpha = 1.0 - confidence
    j = np.arange(count + 1)
    log_fact = np.concatenate([[0.0], np.cumsum(np.log(np.arange(1, count + 1)))])

    def cdf(lam: float) -> float:  # P(X <= count) for X ~ Poisson(lam), in log space
        terms = j * math.log(lam) - lam - log_fact
        m = float(terms.max())
        return math.exp(m) * float(np.exp(terms - m).sum())

    lo, hi = 0.0, max(10.0, 4.0 * (count + 5))
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        lo, hi = (mid, hi) if cdf(mid) > alpha else (lo, mid)
    return hi / exposure


def exposure_needed(rate: float, confidence: float = 0.95) -> float:
    """Exposure (the unit of 1 / ``rate``) that, with no event at all, shows ``rate`` at
    ``confidence``: the Poisson bound after zero events."""
    return -math.log(1.0 - confidence) / rate


@dataclass(frozen=True)
class AlarmRate:
    """Alarm events counted over nominal operation, with the exact upper bound on their rate."""

    events: int
    hours: float
    episodes: int
    """Episodes (or pieces of log) the events were counted over."""
    episodes_alarmed: int
    """Of those, how many raised an alarm at all."""
    confidence: float
    events_by_gate: dict[str, int] = field(default_factory=dict)
    """Events by the gate with the highest risk at their first step."""

    @property
    def per_hour(self) -> float:
        return self.events / self.hours if self.hours > 0 else math.nan

    @property
    def upper_bound(self) -> float:
        """Upper bound on the events per hour at :attr:`confidence`."""
        return poisson_upper(self.events, self.hours, self.confidence)

    def __add__(self, other: AlarmRate) -> AlarmRate:
        gates = dict(self.events_by_gate)
        for g, n in other.events_by_gate.items():
            gates[g] = gates.get(g, 0) + n
        return AlarmRate(self.events + other.events, self.hours + other.hours,
                         self.episodes + other.episodes,
                         self.episodes_alarmed + other.episodes_alarmed, self.confidence,
                         gates)  # fmt: skip


def count_alarms(streams: Iterable[Mapping[str, np.ndarray]], dt: float, event_gap_s: float,
                 confidence: float = 0.95) -> AlarmRate:  # fmt: skip
    """Alarm events of streamed nominal episodes (:meth:`rapt.calibrate.gates.Calibration.stream`
    output: a ``risk`` and a risk per gate, each (T,)), merged within ``event_gap_s``."""
    gap = gap_steps(event_gap_s, dt)
    events, steps, episodes, alarmed, by_gate = 0, 0, 0, 0, {}
    for r in streams:
        alarm = np.asarray(r["risk"]) > 1.0
        starts = event_starts(alarm, gap)
        events += len(starts)
        steps += alarm.size
        episodes += 1
        alarmed += bool(starts)
        for s in starts:
            g = deciding_gate(r, s) if all(k in r for k in GATES) else "risk"
            by_gate[g] = by_gate.get(g, 0) + 1
    return AlarmRate(events, steps * dt / 3600.0, episodes, alarmed, confidence, by_gate)


__all__ = ["GATES", "AlarmRate", "count_alarms", "count_events", "deciding_gate",
           "event_starts", "exposure_needed", "gap_steps", "poisson_upper"]  # fmt: skip
