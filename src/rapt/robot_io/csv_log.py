"""Import a CSV deploy log: one row per sample, a time column and one column per named value.

Layout (header row required)::

    time,base_ang_vel_x,...,q_left_hip_pitch,...,action.act_left_hip_pitch,...
    0.000,0.012,...

The time column is recognised by its name: ``time``, ``t``, ``timestamp``, ``stamp``,
``seconds`` and the like, with the unit in the name (``Time(s)``, ``time [ms]``, ``time_s``,
``time_ns``, ``stamp_us``) or, without one, from the values (epoch nanoseconds, microseconds or
milliseconds by their size, else seconds). A mapping may name it (``time_column:``,
``time_unit:``). Observation columns carry the checkpoint's dimension names; action columns the
action names prefixed with ``action.`` (the G1 uses ``act_<joint>`` for both the last action in
the observation and the action itself). Rows may come at any rate: they are resampled to the
monitor rate like any other log, and an empty cell makes that row missing for its group (a gap
if it lasts longer than ``max_gap_ms``).
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from rapt.errors import ConfigError, DataError
from rapt.robot_io.extract import Stream
from rapt.robot_io.mapping import Mapping, Source

ACTION_PREFIX = "action."
TIME_FACTORS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
"""Nanoseconds per unit of the time column."""
_UNIT_WORDS = {
    "s": "s", "sec": "s", "secs": "s", "second": "s", "seconds": "s",
    "ms": "ms", "msec": "ms", "msecs": "ms", "millis": "ms", "millisec": "ms",
    "milliseconds": "ms",
    "us": "us", "\u00b5s": "us", "usec": "us", "usecs": "us", "micros": "us",
    "microseconds": "us",
    "ns": "ns", "nsec": "ns", "nsecs": "ns", "nanos": "ns", "nanosec": "ns",
    "nanoseconds": "ns",
}  # fmt: skip
_TIME_WORDS = {
    "time", "t", "timestamp", "stamp", "times", "elapsed", "elapsed_time", "log_time",
    "ros_time", "rostime", "time_stamp", "header.stamp", "field.header.stamp", "%time",
    "__time", "unix_time", "epoch",
}  # fmt: skip
_UNIT_NAMES = {"s": "seconds", "ms": "milliseconds", "us": "microseconds", "ns": "nanoseconds"}


def _time_name(name: str) -> str | None:
    """The unit ("s", "ms", "us", "ns"; "" when the name has none) if ``name`` is a time column."""
    n = name.strip().lower()
    m = re.fullmatch(r"(.*?)\s*[\(\[\{]\s*([^\)\]\}]+?)\s*[\)\]\}]", n)  # Time(s), time [ms]
    if m:
        base, unit = m[1].strip(), _UNIT_WORDS.get(m[2])
        return unit if unit and base in _TIME_WORDS else None
    if n in _TIME_WORDS:
        return ""
    if n in ("seconds", "secs", "sec", "nanoseconds", "milliseconds", "microseconds"):
        return _UNIT_WORDS[n]
    m = re.fullmatch(r"(.+?)[_\s\.-]+([a-z\u00b5]+)", n)  # time_s, stamp_ns, time.sec
    if m and m[1] in _TIME_WORDS and m[2] in _UNIT_WORDS:
        return _UNIT_WORDS[m[2]]
    return None


def time_column(
    header: list[str], path: str | os.PathLike = "<csv>", mapping: Mapping | None = None
) -> tuple[int, str | None]:
    """(index, unit or None to take from the values) of a CSV log's time column.

    The mapping's ``time_column`` / ``time_unit`` when it names them, else the first column
    whose name is a time name. The error lists the columns and says how to name the time.
    """
    names = [h.strip() for h in header]
    want = getattr(mapping, "time_column", None)
    unit = getattr(mapping, "time_unit", None)
    if want is not None:
        if want not in names:
            raise ConfigError(
                f"{mapping.source}: time_column {want!r} is not a column of {path}; its columns: "
                f"{_columns(names)}; fix 'time_column:'"
            )
        j = names.index(want)
        return j, unit or _time_name(want) or None
    for j, h in enumerate(names):
        u = _time_name(h)
        if u is not None:
            return j, unit or u or None
    raise DataError(
        f"{path}: no time column among its columns {_columns(names)}; name it 'time' (seconds), "
        "'Time(s)', 'time_ms' or 'time_ns', or give a mapping (-m) with 'time_column: NAME' "
        "(and 'time_unit: s|ms|us|ns')"
    )


def _columns(names: list[str]) -> str:
    shown = ", ".join(repr(n) for n in names[:12])
    return f"[{shown}{f', ... ({len(names)} in all)' if len(names) > 12 else ''}]"


def _unit_from_values(t: np.ndarray) -> str:
    """Epoch times by their size (2026 is 1.8e9 s, 1.8e12 ms, 1.8e15 us, 1.8e18 ns), else s."""
    t = t[np.isfinite(t)]
    size = float(np.median(np.abs(t))) if t.size else 0.0
    return "ns" if size > 1e17 else "us" if size > 1e14 else "ms" if size > 1e11 else "s"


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
            topic="",
            fields=list(dim_names),
            where=f"{path}: observation columns",
        )
    ]
    act = (
        [
            Source(
                names=list(action_names),
                topic="",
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
    time_column(header, p)  # refuses a log without one, naming the columns
    # further time columns (rostopic's '%time' beside 'field.header.stamp') are no channels
    cols = [h for h in header if h and _time_name(h) is None]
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
    tcol, unit = time_column(header, p, mapping)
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
    how = "from its name" if unit else "from its values"
    unit = unit or _unit_from_values(table[:, tcol])
    clock = f"column {header[tcol].strip()!r} in {_UNIT_NAMES[unit]} ({how})"
    times = np.round(table[:, tcol] * TIME_FACTORS[unit]).astype(np.int64)
    out = []
    for s in mapping.observation + mapping.action:
        missing = [c for c in s.fields if c not in col]
        if missing:
            raise DataError(
                f"{p}: missing column(s) {missing[:5]} ({len(missing)}) for "
                f"{s.where}; name the columns after the checkpoint's dimensions "
                f"(actions prefixed '{ACTION_PREFIX}')"
            )
        if not s.topic:  # gap reports name the columns a source reads
            more = f", ... ({len(s.fields)})" if len(s.fields) > 3 else ""
            s = replace(s, topic=f"columns {', '.join(s.fields[:3])}{more}")
        v = table[:, [col[c] for c in s.fields]]
        ok = np.isfinite(v).all(axis=1) & np.isfinite(table[:, tcol])
        order = np.argsort(times[ok], kind="stable")
        out.append(Stream(s, times[ok][order], ((v[ok] - s.offset) * s.scale)[order], clock))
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
