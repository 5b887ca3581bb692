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

import numpy as np

from rapt._text import duration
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
    """One line: each part's length and pieces, with the calibration pieces' log times."""
    mins = split_minutes(split)
    calib_at = ", ".join(f"{s:.0f}" for s in mins["calib"]["start_s"][:6])
    return (
        f"train {duration(mins['train']['minutes'] * 60)} ({mins['train']['episodes']} pieces), "
        f"validation {duration(mins['val']['minutes'] * 60)} ({mins['val']['episodes']}), "
        f"calibration {duration(mins['calib']['minutes'] * 60)} ({mins['calib']['episodes']}"
        f"{'; from ' + calib_at + ' s' if calib_at else ''})"
    )


MIN_CALIBRATION_S = 60.0
"""Below this much calibration log, 'rapt train' says how little its gates rest on."""
MAX_VALIDATION_FLAGGED = 0.05
"""Above this share of flagged validation steps (nominal log), 'rapt train' warns loudly."""


def calibration_check(ckpt, split) -> dict:
    """How well train's own calibration holds on the validation pieces (nominal log it never saw).

    Returns calibration and validation seconds, the share of validation steps the calibrated
    gates flag (after each piece's warm-up), and ``warning`` when the calibration is shorter
    than :data:`MIN_CALIBRATION_S` or flags more than :data:`MAX_VALIDATION_FLAGGED`.
    """
    from rapt.monitor.scorer import Scorer

    cal = ckpt.require_calibration()
    flagged = steps = 0
    for scores, obs, valid in Scorer(ckpt).score_episodes(split.val):
        v = valid.copy()
        v[: cal.config.warmup_steps] = False
        risk = cal.episode_risk(scores, obs, v)
        flagged += int(np.sum((risk > 1.0) & v))
        steps += int(v.sum())
    out = {
        "calibration_s": float(split.calib.n_steps * split.calib.dt),
        "calibration_pieces": len(split.calib),
        "validation_s": float(split.val.n_steps * split.val.dt),
        "validation_flagged_fraction": flagged / steps if steps else float("nan"),
    }
    share = out["validation_flagged_fraction"]
    if out["calibration_s"] < MIN_CALIBRATION_S or share > MAX_VALIDATION_FLAGGED:
        out["warning"] = (
            f"the gates were calibrated on {duration(out['calibration_s'])} of log "
            f"({out['calibration_pieces']} piece(s)): too little to set them. On the "
            f"{duration(out['validation_s'])} of validation log (nominal, not used by the "
            f"calibration) they flag {share:.0%} of steps. Fix: record more nominal log, or "
            "recalibrate on all of it with 'rapt calibrate-logs CKPT LOG... -m MAPPING "
            "--chunk-s S' (every piece; with a cross-validated false-alarm count), or on "
            "separate nominal logs with 'rapt calibrate CKPT LOG --from-logs'"
        )
        out["loud"] = bool(share > MAX_VALIDATION_FLAGGED)
    return out


__all__ = [
    "LogEpisodes",
    "calibration_check",
    "chunk",
    "describe_split",
    "episodes_from_logs",
    "is_log",
    "split_minutes",
]
