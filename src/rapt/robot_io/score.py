"""Score a robot log with a calibrated checkpoint: read, resample, stream through the monitor."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rapt.checkpoint import Checkpoint
from rapt.errors import ConfigError
from rapt.monitor.monitor import Monitor
from rapt.monitor.verdict import Verdict
from rapt.robot_io.mapping import Mapping, load_mapping
from rapt.robot_io.resample import Resampled, resample


@dataclass
class ScoredLog:
    """Verdicts per segment and step, with the resampled log they came from."""

    log: Resampled
    verdicts: list[list[Verdict]]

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
        return {
            **self.log.summary(),
            "alarm_events": self.n_alarms,
            "anomalous_steps": int(flags.sum()),
            "max_risk": float(np.max(risks[np.isfinite(risks)], initial=0.0)),
        }


def load_log(
    log: str | os.PathLike,
    ckpt: Checkpoint,
    mapping: str | os.PathLike | dict | Mapping | None,
    max_gap_ms: float | None = None,
) -> Resampled:
    """Read an MCAP / ROS 2 bag / CSV log into episodes in the checkpoint's layout and rate."""
    p = Path(log)
    if p.suffix == ".csv":
        from rapt.robot_io.csv_log import csv_mapping, read_csv_streams

        m = (
            load_mapping(mapping)
            if mapping is not None
            else csv_mapping(
                ckpt.dim_names,
                ckpt.action_names if _needs_actions(ckpt) else None,
                str(p),
                max_gap_ms,
            )
        )
        streams = read_csv_streams(p, m)
    else:
        if mapping is None:
            raise ConfigError(
                f"{p}: a mapping is needed for MCAP / ROS 2 bags; pass --mapping "
                "FILE.yaml or --mapping g1 (the built-in Unitree G1 LowState mapping)"
            )
        m = load_mapping(mapping)
        from rapt.robot_io.extract import read_streams

        streams = None
    actions = ckpt.action_names if _needs_actions(ckpt) else None
    m.check_layout(ckpt.dim_names, actions)
    if m.rate_hz is not None and abs(m.rate_hz * ckpt.dt - 1.0) > 1e-6:
        raise ConfigError(
            f"{m.source}: rate_hz={m.rate_hz:g} but the checkpoint runs at "
            f"{1 / ckpt.dt:g} Hz; set rate_hz: {1 / ckpt.dt:g} (the monitor must run "
            "at the rate it was trained at)"
        )
    if max_gap_ms is not None:
        from dataclasses import replace

        m = replace(m, max_gap_ms=max_gap_ms)
    if streams is None:
        streams = read_streams(p, m)
    return resample(streams, m, ckpt.dt, source=str(p), order=(ckpt.dim_names, actions))


def _needs_actions(ckpt: Checkpoint) -> bool:
    return ckpt.model.objective == "forward_dynamics"


def stream_verdicts(monitor: Monitor, log: Resampled) -> list[list[Verdict]]:
    """Run every segment through ``monitor`` (reset at each segment start)."""
    eps = log.episodes
    out = []
    for i, obs in enumerate(eps.obs):
        monitor.reset()
        act = eps.actions[i] if eps.actions is not None else None
        out.append(
            [monitor.step(obs[t], None if act is None else act[t]) for t in range(obs.shape[0])]
        )
    return out


def score_log(
    checkpoint: str | os.PathLike,
    log: str | os.PathLike,
    mapping: str | os.PathLike | dict | Mapping | None = None,
    out: str | os.PathLike | None = None,
    warn_risk: float = 0.7,
    max_gap_ms: float | None = None,
) -> ScoredLog:
    """Score ``log``; with ``out`` write the annotated MCAP (input channels + rapt topics)."""
    ckpt = Checkpoint.load(checkpoint)
    res = load_log(log, ckpt, mapping, max_gap_ms)
    monitor = Monitor.from_checkpoint(checkpoint)
    scored = ScoredLog(res, stream_verdicts(monitor, res))
    if out is not None:
        from rapt.robot_io.resample import NS
        from rapt.robot_io.writer import write_annotated

        gap_ns = [res.t0_ns + int(round(g.start_s * NS)) for g in res.gaps]
        write_annotated(
            out,
            scored.verdicts,
            res.tick_ns,
            ckpt.dim_names,
            copy_from=log if Path(log).suffix == ".mcap" else None,
            gap_ns=gap_ns,
            warn_risk=warn_risk,
        )
    return scored
