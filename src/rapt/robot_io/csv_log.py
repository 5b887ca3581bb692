"""Import a CSV deploy log: one row per sample, a time column and one column per named value.

Layout (header row required)::

    time,base_ang_vel_x,...,q_left_hip_pitch,...,action.act_left_hip_pitch,...
    0.000,0.012,...

``time`` is in seconds (``time_ns`` in nanoseconds also works). Observation columns carry the
checkpoint's dimension names; action columns the action names prefixed with ``action.`` (the G1
uses ``act_<joint>`` for both the last action in the observation and the action itself). Rows
may come at any rate: they are resampled to the monitor rate like any other log, and an empty
cell makes that row missing for its group (a gap if it lasts longer than ``max_gap_ms``).
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from rapt.errors import DataError
from rapt.robot_io.extract import Stream
from rapt.robot_io.mapping import Mapping, Source

ACTION_PREFIX = "action."


def csv_mapping(
    dim_names: list[str],
    action_names: list[str] | None,
    path: str = "<csv>",
    max_gap_ms: float | None = None,
) -> Mapping:
    """The implicit mapping of a CSV deploy log: one source for the observation, one for actions."""
    obs = [
        Source(
            names=list(dim_names),
            topic="csv",
            fields=list(dim_names),
            where=f"{path}: observation columns",
        )
    ]
    act = (
        [
            Source(
                names=list(action_names),
                topic="csv",
                fields=[ACTION_PREFIX + a for a in action_names],
                where=f"{path}: action columns",
            )
        ]
        if action_names
        else []
    )
    return Mapping(observation=obs, action=act, max_gap_ms=max_gap_ms, source=str(path))


def csv_header_names(path: str | os.PathLike) -> tuple[list[str], list[str] | None]:
    """(observation names, action names or None) from a CSV deploy log's header row."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"CSV log {p} not found")
    with open(p, newline="") as f:
        header = [h.strip() for h in next(csv.reader(f), [])]
    cols = [h for h in header if h and h not in ("time", "time_ns")]
    obs = [h for h in cols if not h.startswith(ACTION_PREFIX)]
    act = [h[len(ACTION_PREFIX) :] for h in cols if h.startswith(ACTION_PREFIX)]
    if not obs:
        raise DataError(
            f"{p}: no observation columns in the header {header[:6]}; see docs/robot_io.md"
        )
    return obs, act or None


def read_csv_streams(path: str | os.PathLike, mapping: Mapping) -> list[Stream]:
    """One stream per mapping source; each source's ``fields`` are column names."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"CSV log {p} not found")
    with open(p, newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise DataError(
                f"{p}: empty file; a header row with 'time' and one column per dimension is needed"
            ) from None
        rows = [r for r in reader if r]
    col = {h.strip(): i for i, h in enumerate(header)}
    if "time" in col:
        tcol, factor = col["time"], 1e9
    elif "time_ns" in col:
        tcol, factor = col["time_ns"], 1.0
    else:
        raise DataError(f"{p}: no 'time' (seconds) or 'time_ns' column; columns: {header[:6]} ...")
    table = np.full((len(rows), len(header)), np.nan)
    for i, r in enumerate(rows):
        for j, cell in enumerate(r[: len(header)]):
            cell = cell.strip()
            if cell:
                try:
                    table[i, j] = float(cell)
                except ValueError:
                    raise DataError(
                        f"{p}: line {i + 2}, column {header[j]!r}: {cell!r} is not a number"
                    ) from None
    times = np.round(table[:, tcol] * factor).astype(np.int64)
    out = []
    for s in mapping.observation + mapping.action:
        missing = [c for c in s.fields if c not in col]
        if missing:
            raise DataError(
                f"{p}: missing column(s) {missing[:5]} ({len(missing)}) for "
                f"{s.where}; name the columns after the checkpoint's dimensions "
                f"(actions prefixed '{ACTION_PREFIX}')"
            )
        v = table[:, [col[c] for c in s.fields]]
        ok = np.isfinite(v).all(axis=1) & np.isfinite(table[:, tcol])
        order = np.argsort(times[ok], kind="stable")
        out.append(Stream(s, times[ok][order], ((v[ok] - s.offset) * s.scale)[order]))
    return out


def write_csv_log(episodes, path: str | os.PathLike, episode: int = 0, t0: float = 0.0) -> Path:
    """Write one episode as a CSV deploy log (the importer's format; used for tests and examples)."""
    p = Path(path)
    obs = episodes.obs[episode]
    act = episodes.actions[episode] if episodes.actions is not None else None
    header = ["time", *episodes.dim_names]
    if act is not None:
        header += [ACTION_PREFIX + a for a in episodes.action_names]
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for t in range(obs.shape[0]):
            row = [f"{t0 + t * episodes.dt:.6f}", *(repr(float(x)) for x in obs[t])]
            if act is not None:
                row += [repr(float(x)) for x in act[t]]
            w.writerow(row)
    return p
