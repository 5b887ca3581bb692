"""Nominal episodes for training from robot logs: read, window, resample, chunk.

A real log is usually a few long continuous segments, while training splits by episode into
train / validation / calibration. So every segment is cut into pieces of ``chunk_s`` seconds
(a remainder shorter than half a piece joins the piece before it), and the pieces are the
episodes. Each piece remembers its log and its start in seconds from the log start
(``meta``), so the split can be reported in log time.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

from rapt.data.episodes import Episodes
from rapt.errors import ConfigError, DataError
from rapt.robot_io.mapping import Mapping
from rapt.robot_io.resample import Resampled

LOG_SUFFIXES = (".mcap", ".bag", ".db3", ".csv")


def is_log(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a robot log (MCAP, ROS 1/2 bag, CSV deploy log), not an episode file."""
    from pathlib import Path

    p = Path(path)
    return p.suffix in LOG_SUFFIXES or (p.is_dir() and (p / "metadata.yaml").is_file())


def chunk(episodes: Episodes, chunk_steps: int) -> Episodes:
    """Cut every episode into pieces of ``chunk_steps``; ``meta`` keeps log and start time."""
    if chunk_steps < 2:
        raise ConfigError(f"chunk of {chunk_steps} steps; give --chunk-s of at least 2 periods")
    obs, act, meta = [], [], []
    for i, o in enumerate(episodes.obs):
        starts = list(range(0, o.shape[0], chunk_steps))
        if len(starts) > 1 and o.shape[0] - starts[-1] < chunk_steps // 2:
            starts.pop()  # a short remainder joins the piece before it
        ends = starts[1:] + [o.shape[0]]
        base = (episodes.meta[i] if episodes.meta else {}) or {}
        for a, b in zip(starts, ends, strict=True):
            obs.append(o[a:b])
            if episodes.actions is not None:
                act.append(episodes.actions[i][a:b])
            meta.append(
                {
                    **base,
                    "start_s": float(base.get("start_s", 0.0)) + a * episodes.dt,
                    "seconds": (b - a) * episodes.dt,
                }
            )
    return Episodes(
        obs=obs,
        dim_names=list(episodes.dim_names),
        actions=act or None,
        action_names=episodes.action_names if act else None,
        dt=episodes.dt,
        meta=meta,
        source=episodes.source,
    )


@dataclass
class LogEpisodes:
    """Episodes read from logs, with what was read."""

    episodes: Episodes
    mapping: Mapping
    logs: list[Resampled]


def episodes_from_logs(
    logs: Sequence[str | os.PathLike],
    mapping,
    chunk_s: float = 10.0,
    start_s: float | None = None,
    end_s: float | None = None,
    max_gap_ms: float | None = None,
) -> LogEpisodes:
    """Read nominal logs at the mapping's rate and chunk them into episodes of ``chunk_s``."""
    from rapt.robot_io.score import read_log

    if not chunk_s > 0:
        raise ConfigError(f"--chunk-s {chunk_s}; give the episode length in seconds (e.g. 10)")
    if not logs:
        raise ConfigError("no logs given; pass one or more MCAP / bag / CSV files")
    read, mappings = [], []
    for p in logs:
        res, m = read_log(p, mapping, max_gap_ms=max_gap_ms, start_s=start_s, end_s=end_s)
        read.append(res)
        mappings.append(m)
    eps = Episodes.concat([r.episodes for r in read])
    eps.source = ", ".join(str(p) for p in logs)
    pieces = chunk(eps, max(2, int(round(chunk_s / eps.dt))))
    if len(pieces) < 3:
        raise DataError(
            f"{eps.source}: {eps.n_steps * eps.dt:.1f} s of log give {len(pieces)} piece(s) of "
            f"{chunk_s:g} s; training needs at least 3 (train, validation, calibration): lower "
            "--chunk-s or give more log"
        )
    return LogEpisodes(pieces, mappings[0], read)


def split_minutes(split) -> dict[str, dict]:
    """Minutes and episodes of each part of a train / validation / calibration split."""
    out = {}
    for name, part in (("train", split.train), ("val", split.val), ("calib", split.calib)):
        starts = [m.get("start_s") for m in (part.meta or []) if m]
        out[name] = {
            "episodes": len(part),
            "minutes": float(part.n_steps * part.dt / 60.0),
            "start_s": sorted(float(s) for s in starts if s is not None),
        }
    return out


def describe_split(split) -> str:
    """One line: each part's minutes and episodes, with the calibration pieces' log times."""
    mins = split_minutes(split)
    calib_at = ", ".join(f"{s:.0f}" for s in mins["calib"]["start_s"][:6])
    return (
        f"train {mins['train']['minutes']:.2f} min ({mins['train']['episodes']} pieces), "
        f"validation {mins['val']['minutes']:.2f} min ({mins['val']['episodes']}), "
        f"calibration {mins['calib']['minutes']:.2f} min ({mins['calib']['episodes']}"
        f"{'; from ' + calib_at + ' s' if calib_at else ''})"
    )


__all__ = [
    "LogEpisodes",
    "chunk",
    "describe_split",
    "episodes_from_logs",
    "is_log",
    "split_minutes",
]
