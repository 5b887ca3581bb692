"""Score a robot log with a calibrated checkpoint: read, resample, stream through the monitor."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rapt.checkpoint import Checkpoint
from rapt.errors import ConfigError, DataError
from rapt.monitor.monitor import Monitor
from rapt.monitor.verdict import Verdict
from rapt.robot_io.mapping import Mapping, load_mapping
from rapt.robot_io.resample import Resampled, resample


@dataclass
class AlarmEvent:
    """One alarm: a run of anomalous steps, with its length and its peak risk."""

    start_s: float
    """Seconds from the log start of its first anomalous step."""
    end_s: float
    """Seconds from the log start of the step after its last anomalous one."""
    peak_risk: float
    """The highest risk over the event (not the risk at its onset); inf when a step of it could
    not be scored (NaN or stale input), written as null in JSON."""
    peak_s: float
    gate: str | None
    """The gate that decided the peak step."""
    triggered: tuple[str, ...]
    """Channels that fired during the event, first seen first."""
    steps: int = 0
    data_quality: str | None = None
    """The first data-quality reason of the event (a frozen channel, a stale timestamp, bad
    input), naming the channel; None when only the gates fired."""

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def to_dict(self) -> dict:
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "duration_s": self.duration_s,
            "steps": self.steps,
            "peak_risk": self.peak_risk if np.isfinite(self.peak_risk) else None,
            "unscorable_input": not bool(np.isfinite(self.peak_risk)),
            "peak_s": self.peak_s,
            "gate": self.gate,
            "triggered": list(self.triggered),
            "data_quality": self.data_quality,
        }


class EventTracker:
    """Turns a stream of verdicts into :class:`AlarmEvent` s; ``step`` returns an event that ended."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self._open: AlarmEvent | None = None

    @property
    def is_open(self) -> bool:
        """An event is under way (the last verdict was an anomaly)."""
        return self._open is not None

    def step(self, v: Verdict, t_s: float) -> AlarmEvent | None:
        ev = self._open
        if v.is_anomaly:
            if ev is None:
                ev = self._open = AlarmEvent(t_s, t_s + self.dt, v.risk, t_s, v.gate, ())
            ev.steps += 1
            ev.end_s = t_s + self.dt
            if ev.data_quality is None and v.data_quality:
                ev.data_quality = v.data_quality
            if v.risk > ev.peak_risk:
                ev.peak_risk, ev.peak_s, ev.gate = v.risk, t_s, v.gate
            new = [c for c in v.triggered if c not in ev.triggered]
            if new:
                ev.triggered = ev.triggered + tuple(new)
            return None
        return self.close()

    def close(self) -> AlarmEvent | None:
        """End the open event (at a segment end or a reset); returns it, or None."""
        ev, self._open = self._open, None
        return ev


def alarm_events(verdicts: list[list[Verdict]], seconds: list[np.ndarray], dt: float) -> list:
    """Every alarm event of scored segments (an event never spans a segment boundary)."""
    out = []
    for seg, t in zip(verdicts, seconds, strict=True):
        tr = EventTracker(dt)
        for v, ts in zip(seg, t, strict=True):
            ev = tr.step(v, float(ts))
            if ev is not None:
                out.append(ev)
        ev = tr.close()
        if ev is not None:
            out.append(ev)
    return out


def gate_breakdown(verdicts: list[list[Verdict]], events: list[AlarmEvent]) -> dict:
    """Per gate: the anomalous steps it decided, their share, and the events it decided at
    their peak; ``over_boundary_steps`` counts every step where that gate's own risk passed 1."""
    flat = [v for seg in verdicts for v in seg]
    n_anom = sum(v.is_anomaly for v in flat)
    decided: dict[str, int] = {}
    over: dict[str, int] = {}
    for v in flat:
        if v.is_anomaly:
            g = v.gate or "unknown"
            decided[g] = decided.get(g, 0) + 1
        for g, r in v.gates.items():
            over.setdefault(g, 0)
            if r > 1.0:
                over[g] += 1
    ev_gate: dict[str, int] = {}
    for ev in events:
        g = ev.gate or "unknown"
        ev_gate[g] = ev_gate.get(g, 0) + 1
    names = list(dict.fromkeys([*over, *decided, *ev_gate]))
    return {
        g: {
            "anomalous_steps": decided.get(g, 0),
            "share_of_anomalous_steps": decided.get(g, 0) / n_anom if n_anom else 0.0,
            "events": ev_gate.get(g, 0),
            "share_of_events": ev_gate.get(g, 0) / len(events) if events else 0.0,
            "over_boundary_steps": over.get(g, 0),
        }
        for g in names
    }


@dataclass
class ScoredLog:
    """Verdicts per segment and step, with the resampled log they came from."""

    log: Resampled
    verdicts: list[list[Verdict]]

    @property
    def events(self) -> list[AlarmEvent]:
        """Alarm events: runs of anomalous steps, with start, duration and peak risk."""
        seconds = [self.log.seconds(t) for t in self.log.tick_ns]
        return alarm_events(self.verdicts, seconds, self.log.episodes.dt)

    @property
    def n_alarms(self) -> int:
        """Alarm events: steps where the verdict turns anomalous."""
        n = 0
        for seg in self.verdicts:
            flags = np.array([v.is_anomaly for v in seg])
            n += int(np.sum(flags[1:] & ~flags[:-1]) + flags[0]) if flags.size else 0
        return n

    def summary(self) -> dict:
        risks = np.concatenate([[v.risk for v in seg] for seg in self.verdicts])
        flags = np.concatenate([[v.is_anomaly for v in seg] for seg in self.verdicts])
        events = self.events
        return {
            **self.log.summary(),
            "alarm_events": len(events),
            "anomalous_steps": int(flags.sum()),
            "anomalous_fraction": float(flags.mean()) if flags.size else 0.0,
            "alarm_seconds": float(sum(e.duration_s for e in events)),
            "max_risk": float(np.max(risks[np.isfinite(risks)], initial=0.0)),
            "events": [e.to_dict() for e in events],
            "gates": gate_breakdown(self.verdicts, events),
        }


def read_log(
    log: str | os.PathLike,
    mapping: str | os.PathLike | dict | Mapping | None,
    dt: float | None = None,
    order: tuple[list[str], list[str] | None] | None = None,
    max_gap_ms: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> tuple[Resampled, Mapping]:
    """Read and resample a log with ``mapping`` at period ``dt`` (default: the mapping's rate).

    A CSV deploy log needs no mapping: its columns name the dimensions (``action.`` prefix for
    actions), or ``order`` does.
    """
    p = Path(log)
    if p.suffix == ".csv":
        from rapt.robot_io.csv_log import csv_header_names, csv_mapping

        if mapping is not None:
            m = load_mapping(mapping)
        else:
            names, actions = order if order is not None else csv_header_names(p)
            m = csv_mapping(names, actions, str(p), max_gap_ms)
    else:
        if mapping is None:
            raise ConfigError(
                f"{p}: a mapping is needed for MCAP / ROS bags; pass --mapping "
                "FILE.yaml or --mapping g1 (the built-in Unitree G1 LowState mapping)"
            )
        m = load_mapping(mapping)
    if order is not None:
        m.check_layout(order[0], order[1])
    csv_rate = p.suffix == ".csv" and mapping is None and dt is None
    if csv_rate:  # a CSV deploy log without a mapping: the monitor runs at the rows' rate
        from rapt.robot_io.csv_log import read_csv_streams

        streams = read_csv_streams(p, m)
        times = streams[0].times
        if times.size < 2:
            raise DataError(f"{p}: {times.size} row(s); a log needs at least 2 rows")
        dt = round(float(np.median(np.diff(times))) / 1e9, 6)
    elif dt is None:
        if m.rate_hz is None:
            raise ConfigError(
                f"{m.source}: no rate_hz; add 'rate_hz: 50' (the monitor rate) to the mapping"
            )
        dt = 1.0 / m.rate_hz
    elif m.rate_hz is not None and abs(m.rate_hz * dt - 1.0) > 1e-6:
        raise ConfigError(
            f"{m.source}: rate_hz={m.rate_hz:g} but the checkpoint runs at "
            f"{1 / dt:g} Hz; set rate_hz: {1 / dt:g} (the monitor must run "
            "at the rate it was trained at)"
        )
    if max_gap_ms is not None:
        from dataclasses import replace

        m = replace(m, max_gap_ms=max_gap_ms)
    if csv_rate:
        pass
    elif p.suffix == ".csv":
        from rapt.robot_io.csv_log import read_csv_streams

        streams = read_csv_streams(p, m)
    else:
        from rapt.robot_io.extract import read_streams

        streams = read_streams(p, m)
    res = resample(streams, m, dt, source=str(p), order=order, start_s=start_s, end_s=end_s)
    return res, m


def load_log(
    log: str | os.PathLike,
    ckpt: Checkpoint,
    mapping: str | os.PathLike | dict | Mapping | None,
    max_gap_ms: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> Resampled:
    """Read an MCAP / ROS bag / CSV log into episodes in the checkpoint's layout and rate."""
    actions = ckpt.action_names if _needs_actions(ckpt) else None
    res, _ = read_log(log, mapping, ckpt.dt, (ckpt.dim_names, actions), max_gap_ms, start_s, end_s)
    return res


def _needs_actions(ckpt: Checkpoint) -> bool:
    return ckpt.model.objective == "forward_dynamics"


def stream_verdicts(monitor: Monitor, log: Resampled) -> list[list[Verdict]]:
    """Run every segment through ``monitor`` (reset at each segment start), with tick times."""
    eps = log.episodes
    out = []
    for i, obs in enumerate(eps.obs):
        monitor.reset()
        act = eps.actions[i] if eps.actions is not None else None
        stamp = log.seconds(log.tick_ns[i])
        out.append(
            [
                monitor.step(obs[t], None if act is None else act[t], timestamp=float(stamp[t]))
                for t in range(obs.shape[0])
            ]
        )
    return out


def score_log(
    checkpoint: str | os.PathLike,
    log: str | os.PathLike,
    mapping: str | os.PathLike | dict | Mapping | None = None,
    out: str | os.PathLike | None = None,
    warn_risk: float = 0.7,
    max_gap_ms: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    check_staleness: bool | None = None,
) -> ScoredLog:
    """Score ``log``; with ``out`` write the annotated MCAP (input channels + rapt topics).

    ``check_staleness``: also flag a channel frozen for longer than in any nominal calibration
    data (a stuck driver republishing its last value), see :mod:`rapt.monitor.staleness`;
    ``None`` (default): wherever the calibration has the statistics, ``False``: never.
    """
    ckpt = Checkpoint.load(checkpoint)
    res = load_log(log, ckpt, mapping, max_gap_ms, start_s, end_s)
    monitor = Monitor.from_checkpoint(checkpoint, check_staleness=check_staleness)
    scored = ScoredLog(res, stream_verdicts(monitor, res))
    if out is not None:
        from rapt.robot_io.resample import NS
        from rapt.robot_io.writer import write_annotated

        gap_ns = [res.start_ns + int(round(g.start_s * NS)) for g in res.gaps]
        write_annotated(
            out,
            scored.verdicts,
            res.tick_ns,
            ckpt.dim_names,
            copy_from=None if Path(log).suffix == ".csv" else log,
            gap_ns=gap_ns,
            warn_risk=warn_risk,
        )
    return scored
