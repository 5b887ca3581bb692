"""Turn decoded messages into vectors along the mapping's field paths, and read log files.

A path is dotted attributes with optional ``[:]`` (map over a sequence) or ``[i]`` (index):
``imu_state.gyroscope``, ``motor_state[:].q``, ``data``, ``linear.x``. Works on the objects
``mcap_ros2`` decodes and the dataclasses ``rosbags`` returns.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rapt.errors import DataError
from rapt.robot_io.mapping import Mapping, Source

_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[(?::|\d+)\])*)")


def _fields_of(obj: Any) -> list[str]:
    if isinstance(obj, dict):
        return list(obj)
    slots = getattr(obj, "__slots__", None) or getattr(obj, "__dataclass_fields__", None)
    if slots:
        return [s for s in slots if not str(s).startswith("_")]
    return [k for k in vars(obj) if not k.startswith("_")] if hasattr(obj, "__dict__") else []


def _get(obj: Any, name: str) -> Any:
    if isinstance(obj, dict):
        return obj[name]
    return getattr(obj, name)


def resolve(msg: Any, path: str) -> np.ndarray:
    """The values at ``path`` in ``msg`` as a flat float64 array."""
    values = [msg]
    for part in path.split("."):
        m = _TOKEN.fullmatch(part)
        if m is None:
            raise KeyError(f"bad path element {part!r}")
        nxt = []
        for v in values:
            try:
                nxt.append(_get(v, m[1]))
            except (AttributeError, KeyError):
                raise KeyError(f"no field {m[1]!r}; fields here: {_fields_of(v)}") from None
        values = nxt
        for sub in re.findall(r"\[(:|\d+)\]", m[2]):
            if sub == ":":
                values = [x for v in values for x in v]
            else:
                values = [v[int(sub)] for v in values]
    out = []
    for v in values:
        if isinstance(v, bytes | bytearray):
            out.extend(v)
        else:
            out.extend(np.asarray(v, dtype=np.float64).reshape(-1).tolist())
    return np.asarray(out, dtype=np.float64)


def gravity_from_quat(q: np.ndarray) -> np.ndarray:
    """Gravity direction in the body frame, R(q)^T (0, 0, -1), from a unit quaternion (w, x, y, z)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([-2 * (x * z - w * y), -2 * (y * z + w * x), -(1 - 2 * (x * x + y * y))])


def _stamp_ns(msg: Any, path: str) -> int:
    st = msg
    for part in path.split("."):
        st = _get(st, part)
    sec = _get(st, "sec")
    nsec = (
        _get(st, "nanosec") if hasattr(st, "nanosec") or isinstance(st, dict) else _get(st, "nsec")
    )
    return int(sec) * 1_000_000_000 + int(nsec)


@dataclass
class Stream:
    """Timestamped vectors of one source: times (N,) int64 ns, values (N, k) float64."""

    source: Source
    times: np.ndarray
    values: np.ndarray


def vector(src: Source, msg: Any, topic_type: str) -> np.ndarray:
    """The source's vector for one message; errors name the mapping entry and the field."""
    try:
        raw = np.concatenate([resolve(msg, f) for f in src.fields])
    except (KeyError, IndexError, TypeError) as exc:
        raise DataError(
            f"{src.where}: topic {src.topic} ({topic_type}) field {src.fields}: "
            f"{exc}; fix 'field:' in the mapping"
        ) from None
    if src.convert != "none":
        if raw.size != 4:
            raise DataError(
                f"{src.where}: convert {src.convert} needs a 4-element quaternion; "
                f"{src.fields} has {raw.size}"
            )
        raw = gravity_from_quat(raw if src.convert.endswith("wxyz") else raw[[3, 0, 1, 2]])
    if src.index is not None:
        if max(src.index) >= raw.size:
            raise DataError(
                f"{src.where}: index up to {max(src.index)} but {src.fields} has "
                f"{raw.size} elements on topic {src.topic}; fix 'index:'"
            )
        raw = raw[src.index]
    if raw.size != len(src.names):
        raise DataError(
            f"{src.where}: {src.fields} on {src.topic} gives {raw.size} values for "
            f"{len(src.names)} names; fix 'index:' or 'names:'"
        )
    return (raw - src.offset) * src.scale


def iter_log(path: str | os.PathLike, topics: list[str]):
    """(topic, type name, log time ns, decoded message) from an MCAP file or a ROS 2 bag."""
    p = Path(path)
    if p.is_file() and p.suffix == ".mcap":
        from rapt.robot_io.mcap_reader import iter_mcap

        yield from iter_mcap(p, topics)
    elif p.is_dir() or p.suffix == ".db3":
        from rapt.robot_io.rosbag_reader import iter_rosbag

        yield from iter_rosbag(p, topics)
    elif not p.exists():
        raise DataError(f"log {p} not found")
    else:
        raise DataError(
            f"{p}: unknown log format {p.suffix!r}; give an .mcap file, a ROS 2 bag "
            "directory (.db3 or .mcap storage) or a .csv deploy log"
        )


def read_streams(path: str | os.PathLike, mapping: Mapping) -> list[Stream]:
    """One :class:`Stream` per mapping source (observation sources first, then actions)."""
    sources = mapping.observation + mapping.action
    by_topic: dict[str, list[int]] = {}
    for i, s in enumerate(sources):
        by_topic.setdefault(s.topic, []).append(i)
    times: list[list[int]] = [[] for _ in sources]
    vals: list[list[np.ndarray]] = [[] for _ in sources]
    seen_topics: set[str] = set()
    for topic, type_name, t_ns, msg in iter_log(path, list(by_topic)):
        seen_topics.add(topic)
        for i in by_topic.get(topic, ()):
            s = sources[i]
            times[i].append(_stamp_ns(msg, s.stamp) if s.stamp else t_ns)
            vals[i].append(vector(s, msg, type_name))
    missing = [t for t in by_topic if t not in seen_topics]
    if missing:
        raise DataError(
            f"{path}: no messages on topic(s) {missing} named in {mapping.source}; "
            "check the topic names (e.g. 'mcap info' / 'ros2 bag info')"
        )
    out = []
    for i, s in enumerate(sources):
        t = np.asarray(times[i], np.int64)
        order = np.argsort(t, kind="stable")
        out.append(Stream(s, t[order], np.stack(vals[i])[order]))
    return out
