"""Turn decoded messages into vectors along the mapping's field paths, and read log files.

A path is dotted attributes with optional ``[:]`` (map over a sequence) or ``[i]`` (index):
``imu_state.gyroscope``, ``motor_state[:].q``, ``data``, ``linear.x``. A path that ends at a
nested message gives its numeric components in declaration order (``Vector3`` x, y, z;
``Quaternion`` x, y, z, w; ``Twist`` linear then angular), leaving out headers, strings and
covariances. Works on the objects ``mcap_ros2`` decodes, the dataclasses ``rosbags`` returns,
JSON objects and protobuf messages.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rapt.errors import ConfigError, DataError
from rapt.robot_io.mapping import Mapping, Source

_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[(?::|\d+)\])*)")


def _fields_of(obj: Any) -> list[str]:
    if isinstance(obj, dict):
        return list(obj)
    desc = getattr(obj, "DESCRIPTOR", None)  # protobuf
    if desc is not None and hasattr(desc, "fields"):
        return [f.name for f in desc.fields]
    slots = getattr(obj, "__slots__", None) or getattr(obj, "__dataclass_fields__", None)
    if slots:
        return [s for s in slots if not str(s).startswith("_")]
    return [k for k in vars(obj) if not k.startswith("_")] if hasattr(obj, "__dict__") else []


def _get(obj: Any, name: str) -> Any:
    if isinstance(obj, dict):
        return obj[name]
    return getattr(obj, name)


def _skipped(name: str) -> bool:
    return name == "header" or name.endswith("covariance")


def _flatten(v: Any, out: list[float]) -> None:
    """Append the numeric components of ``v`` (a number, array, sequence or nested message)."""
    if isinstance(v, bool | int | float | np.number):
        out.append(float(v))
    elif isinstance(v, np.ndarray):
        out.extend(v.astype(np.float64).reshape(-1).tolist())
    elif isinstance(v, bytes | bytearray):
        out.extend(float(b) for b in v)
    elif isinstance(v, str):
        raise TypeError(f"text value {v[:30]!r} is not a number; pick a numeric field")
    elif isinstance(v, dict):
        for k, x in v.items():
            if not _skipped(str(k)) and not isinstance(x, str):
                _flatten(x, out)
    elif isinstance(v, list | tuple) or (hasattr(v, "__len__") and hasattr(v, "__getitem__")):
        for x in v:
            _flatten(x, out)
    else:
        names = _fields_of(v)
        if not names:
            raise TypeError(f"{type(v).__name__} value has no numeric components")
        for n in names:
            if _skipped(n):
                continue
            x = _get(v, n)
            if not isinstance(x, str):
                _flatten(x, out)


def _walk(msg: Any, path: str) -> list[Any]:
    """The objects at ``path`` (``[:]`` expands a sequence into several)."""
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
    return values


def resolve(msg: Any, path: str) -> np.ndarray:
    """The values at ``path`` in ``msg`` as a flat float64 array."""
    out: list[float] = []
    for v in _walk(msg, path):
        _flatten(v, out)
    return np.asarray(out, dtype=np.float64)


def _names_at(msg: Any, path: str) -> list[str]:
    """The ``name`` list beside the field at ``path`` (a JointState's joint names)."""
    head = path.rsplit(".", 1)[0] + ".name" if "." in path else "name"
    try:
        return [
            str(n) for v in _walk(msg, head) for n in (v if isinstance(v, list | tuple) else [v])
        ]
    except KeyError as exc:
        raise KeyError(f"'joints:' selects by name but {head!r} is missing ({exc})") from None


def gravity_from_quat(q: np.ndarray) -> np.ndarray:
    """Gravity direction in the body frame, R(q)^T (0, 0, -1), from a unit quaternion (w, x, y, z)."""
    norm = float(np.linalg.norm(q))
    if not (math.isfinite(norm) and norm > 0):  # an unset orientation (all zeros): no direction
        return np.full(3, np.nan)
    w, x, y, z = q / norm
    return np.array([-2 * (x * z - w * y), -2 * (y * z + w * x), -(1 - 2 * (x * x + y * y))])


def _stamp_ns(msg: Any, path: str) -> int:
    st = msg
    for part in path.split("."):
        st = _get(st, part)
    names = set(_fields_of(st))
    for sec_key, nsec_key in (
        ("sec", "nanosec"),
        ("sec", "nsec"),
        ("secs", "nsecs"),
        ("seconds", "nanos"),
    ):
        if sec_key in names and nsec_key in names:
            return int(_get(st, sec_key)) * 1_000_000_000 + int(_get(st, nsec_key))
    raise KeyError(f"{path} is not a time stamp (fields {sorted(names)}); expected sec + nanosec")


def has_header_stamp(msg: Any) -> bool:
    """Whether ``msg`` has a non-zero ``header.stamp`` (an unset stamp is 0)."""
    try:
        return _stamp_ns(msg, "header.stamp") > 0
    except (AttributeError, KeyError, TypeError):
        return False


@dataclass
class Stream:
    """Timestamped vectors of one source: times (N,) int64 ns, values (N, k) float64."""

    source: Source
    times: np.ndarray
    values: np.ndarray
    clock: str = "log"
    """Where the times came from: ``log`` (recorder time), ``header.stamp`` or another path;
    for a CSV log ``column NAME`` and the unit."""
    stamped: bool = False
    """The messages carry a non-zero ``header.stamp`` (so the other clock can be compared)."""


def vector(src: Source, msg: Any, topic_type: str) -> np.ndarray:
    """The source's vector for one message; errors name the mapping entry and the field."""
    try:
        raw = np.concatenate([resolve(msg, f) for f in src.fields])
        if src.joints is not None:
            have = _names_at(msg, src.fields[0])
            missing = [j for j in src.joints if j not in have]
            if missing:
                raise KeyError(f"joints {missing[:5]} not in the message's names {have[:8]}")
            if len(have) != raw.size:
                raise KeyError(f"{len(have)} names but {raw.size} values")
            raw = raw[[have.index(j) for j in src.joints]]
    except (KeyError, IndexError, TypeError, AttributeError) as exc:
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
    elif p.is_dir() or p.suffix in (".db3", ".bag"):
        from rapt.robot_io.rosbag_reader import iter_rosbag

        yield from iter_rosbag(p, topics)
    elif not p.exists():
        raise DataError(f"log {p} not found")
    else:
        raise DataError(
            f"{p}: unknown log format {p.suffix!r}; give an .mcap file, a ROS 2 bag "
            "directory (.db3 or .mcap storage), a ROS 1 .bag or a .csv deploy log"
        )


def read_streams(path: str | os.PathLike, mapping: Mapping) -> list[Stream]:
    """One :class:`Stream` per mapping source (observation sources first, then actions)."""
    sources = mapping.observation + mapping.action
    for s in sources:
        if not s.topic:
            raise ConfigError(
                f"{s.where}: missing 'topic:'; {Path(path).name} is a message log, so every "
                "entry names the topic it reads (only a CSV log's entries may leave it out)"
            )
    by_topic: dict[str, list[int]] = {}
    for i, s in enumerate(sources):
        by_topic.setdefault(s.topic, []).append(i)
    times: list[list[int]] = [[] for _ in sources]
    vals: list[list[np.ndarray]] = [[] for _ in sources]
    clocks: list[str | None] = [None] * len(sources)
    stamped = [False] * len(sources)
    seen_topics: set[str] = set()
    for topic, type_name, t_ns, msg in iter_log(path, list(by_topic)):
        seen_topics.add(topic)
        for i in by_topic.get(topic, ()):
            s = sources[i]
            if clocks[i] is None:  # decided on the first message, kept for the whole stream
                clocks[i] = _clock_of(s, mapping.clock, msg)
                stamped[i] = has_header_stamp(msg)
            try:
                times[i].append(t_ns if clocks[i] == "log" else _stamp_ns(msg, clocks[i]))
            except (AttributeError, KeyError, TypeError) as exc:
                raise DataError(
                    f"{s.where}: topic {s.topic} ({type_name}): stamp {clocks[i]!r}: {exc}; "
                    "fix 'stamp:' in the mapping or use 'stamp: log'"
                ) from None
            vals[i].append(vector(s, msg, type_name))
    missing = [t for t in by_topic if t not in seen_topics]
    if missing:
        raise DataError(
            f"{path}: no messages on topic(s) {missing} named in {mapping.source}; "
            "check the topic names (e.g. 'mcap info' / 'ros2 bag info')"
        )
    out = []
    for i, s in enumerate(sources):
        if s.convert != "none" and not np.isfinite(np.stack(vals[i])).any():
            raise DataError(
                f"{s.where}: every quaternion on {s.topic} field {s.fields} has zero length (the "
                "sensor publishes no orientation); remove this entry or map another field"
            )
        t = np.asarray(times[i], np.int64)
        order = np.argsort(t, kind="stable")
        out.append(Stream(s, t[order], np.stack(vals[i])[order], clocks[i] or "log", stamped[i]))
    return out


def _clock_of(src: Source, clock: str, msg: Any) -> str:
    if src.stamp is not None:
        return src.stamp
    return "header.stamp" if clock == "header" and has_header_stamp(msg) else "log"
