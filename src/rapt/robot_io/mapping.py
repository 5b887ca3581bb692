"""The mapping file: which topic and message field gives each named observation and action.

A mapping is YAML (or the same structure as a dict)::

    rate_hz: 50                # monitor rate; omit to use the checkpoint's
    max_gap_ms: 40             # a source older than this at a monitor tick is a gap
    joints: [left_hip_pitch, left_hip_roll, ...]   # expands {joint} in names
    observation:
      - names: base_ang_vel_{axis}     # {axis} expands over x, y, z
        topic: /lowstate
        field: imu_state.gyroscope
      - names: proj_grav_{axis}
        topic: /lowstate
        field: imu_state.quaternion
        convert: gravity_from_quat_wxyz
      - names: q_{joint}
        topic: /lowstate
        field: motor_state[:].q        # [:] maps over a sequence, [3] indexes it
        index: 0-28                    # elements of the vector, "a-b" ranges or a list
        offset: g1_default_pose        # value = (raw - offset) * scale
    action:
      - names: act_{joint}
        topic: /policy/action
        field: data

Each entry (a *source*) yields one vector per message; ``fields`` (a list of paths) may replace
``field``. A path that ends at a nested message (``angular_velocity``, ``orientation``,
``twist.twist``) gives its numeric components in declaration order, covariances and headers left
out. ``lag: 1`` uses the value of the previous monitor tick (0 at the start of a segment), e.g.
the policy's "last action" in its own observation.

Clock: a message with ``header.stamp`` is placed at its stamp (``clock: header``, the default);
``clock: log`` uses the recorder's log time for every source; a source's ``stamp:`` (a path, or
``log``) overrides both.

What a channel means, for the checkpoint's channel schema (:mod:`rapt.channels`): ``kind``
(``joint_position``, ``joint_velocity``, ``joint_torque``/``effort``, ``gyro``, ``gravity``,
``orientation``, ``linear_acc``, ``command``, ``last_action``, ``other``; inferred from standard
field names and converters when omitted), ``group`` (body part for drift and saliency),
``envelope`` (declared limits, ``[lo, hi]`` for every name or one pair per name) and ``unit``.
A source's own ``joints:`` list selects ``sensor_msgs/JointState`` entries by joint name.

Declared envelopes from the robot (:mod:`rapt.envelopes`): ``urdf:`` (a URDF or MJCF, relative
to the mapping file) gives joint position, velocity and effort channels their limits, matched by
joint name and converted like the channel (``offset``, ``scale``); ``gyro_range:`` (rad/s) the
gyro's full-scale range; ``action_clip:`` the policy's clip of the last action. A channel's own
``envelope`` wins.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rapt.channels import BODY_PARTS, ChannelSchema, ChannelSpec
from rapt.errors import ConfigError

CONVERSIONS = ("none", "gravity_from_quat_wxyz", "gravity_from_quat_xyzw")
CLOCKS = ("header", "log")
_SOURCE_KEYS = {
    "names",
    "topic",
    "field",
    "fields",
    "index",
    "joints",
    "scale",
    "offset",
    "convert",
    "lag",
    "stamp",
    "kind",
    "group",
    "envelope",
    "unit",
}
_TOP_KEYS = {
    "rate_hz",
    "max_gap_ms",
    "joints",
    "observation",
    "action",
    "min_segment_steps",
    "clock",
    "envelope",
    "urdf",
    "gyro_range",
    "action_clip",
    "time_column",
    "time_unit",
}
TIME_UNITS = ("s", "ms", "us", "ns")
"""Units of a CSV log's time column (``time_unit:``)."""
KINDS: dict[str, str] = {
    "joint_position": "joint_pos",
    "joint_pos": "joint_pos",
    "position": "joint_pos",
    "joint_velocity": "joint_vel",
    "joint_vel": "joint_vel",
    "velocity": "joint_vel",
    "joint_torque": "joint_torque",
    "joint_effort": "joint_torque",
    "torque": "joint_torque",
    "effort": "joint_torque",
    "gyro": "gyro",
    "angular_velocity": "gyro",
    "gravity": "gravity",
    "orientation": "orientation",
    "linear_acc": "linear_acc",
    "linear_acceleration": "linear_acc",
    "command": "command",
    "last_action": "last_action",
    "other": "other",
}
"""Mapping ``kind`` -> channel-schema role."""
_FIELD_ROLES = {
    "angular_velocity": "gyro",
    "linear_acceleration": "linear_acc",
    "orientation": "orientation",
}
_JOINT_FIELD_ROLES = {"position": "joint_pos", "velocity": "joint_vel", "effort": "joint_torque"}
_AXIS_ROLES = {"gyro", "gravity", "orientation", "linear_acc"}
_NAMED_OFFSETS: dict[str, Any] = {}
"""Named offset vectors (``g1_default_pose``), registered by :mod:`rapt.robot_io.unitree`."""


@dataclass(frozen=True)
class Source:
    """One vector of named dimensions taken from one topic."""

    names: list[str]
    topic: str
    fields: list[str]
    """One path (may contain ``[:]``) or several paths, concatenated."""
    index: list[int] | None = None
    joints: list[str] | None = None
    """Select these entries of a ``JointState``-like message by its ``name`` list."""
    scale: np.ndarray | float = 1.0
    offset: np.ndarray | float = 0.0
    convert: str = "none"
    lag: int = 0
    stamp: str | None = None
    """A path to a time stamp in the message, ``log`` for the log time, None for the clock rule."""
    role: str = "other"
    """Channel-schema role of every name (from ``kind`` or inferred)."""
    group: str | list[str] | None = None
    """Body part of every name, or one per name."""
    envelope: list[tuple[float | None, float | None]] | None = None
    """Declared (lo, hi) per name, or None."""
    unit: str | None = None
    name_joints: list[str | None] | None = None
    """The joint each name belongs to (from ``{joint}`` or ``joints:``)."""
    where: str = "mapping"
    """Where this source was defined (``file.yaml: observation[2]``), quoted in errors."""


@dataclass(frozen=True)
class Mapping:
    """A validated mapping; see the module docstring for the file format."""

    observation: list[Source]
    action: list[Source] = field(default_factory=list)
    rate_hz: float | None = None
    max_gap_ms: float | None = None
    """Default: two monitor periods."""
    min_segment_steps: int = 10
    """Shorter runs between gaps are dropped (and reported)."""
    clock: str = "header"
    """``header``: a message's ``header.stamp`` when it has one, else the log time; ``log``."""
    time_column: str | None = None
    """CSV logs: the column that holds the time (default: recognised by its name)."""
    time_unit: str | None = None
    """CSV logs: that column's unit (s, ms, us, ns; default: from its name, else its values)."""
    envelope: dict[str, tuple[float | None, float | None]] = field(default_factory=dict)
    """Top-level per-name limits; override the sources' ``envelope``."""
    source: str = "<mapping>"
    urdf: str | None = None
    """A URDF or MJCF whose joint limits declare the joint channels' envelopes."""
    gyro_range: float | None = None
    """The IMU's full-scale range (rad/s): the envelope of ``gyro`` channels."""
    action_clip: float | None = None
    """The policy's clip of its raw output: the envelope of ``last_action`` channels."""

    @property
    def dim_names(self) -> list[str]:
        return [n for s in self.observation for n in s.names]

    @property
    def action_names(self) -> list[str]:
        return [n for s in self.action for n in s.names]

    @property
    def topics(self) -> list[str]:
        return sorted({s.topic for s in self.observation + self.action})

    def channel_schema(self, order: list[str] | None = None) -> ChannelSchema:
        """The observation channels' roles, joints, groups and envelope, in ``order``."""
        specs = {}
        for s in self.observation:
            for i, n in enumerate(s.names):
                lo, hi = s.envelope[i] if s.envelope else (None, None)
                lo, hi = self.envelope.get(n, (lo, hi))
                axis = n.rsplit("_", 1)[-1] if s.role in _AXIS_ROLES else None
                specs[n] = ChannelSpec(
                    n,
                    role=s.role,
                    joint=s.name_joints[i] if s.name_joints else None,
                    axis=axis if axis in ("x", "y", "z", "w") else None,
                    group=s.group[i] if isinstance(s.group, list) else s.group,
                    lo=lo,
                    hi=hi,
                    unit=s.unit,
                )
        schema = ChannelSchema(
            tuple(specs[n] for n in (order or self.dim_names)), source=f"mapping {self.source}"
        )
        if self.urdf is None and self.gyro_range is None and self.action_clip is None:
            return schema
        from rapt.envelopes import apply_limits, read_limits

        # a channel recorded as (raw - offset) * scale gets its limits the same way
        transforms = {}
        for s in self.observation:
            for i, n in enumerate(s.names):
                off = s.offset[i] if isinstance(s.offset, np.ndarray) else s.offset
                sc = s.scale[i] if isinstance(s.scale, np.ndarray) else s.scale
                transforms[n] = (float(off), float(sc))
        limits = read_limits(self.urdf) if self.urdf is not None else None
        return apply_limits(schema, limits, transforms=transforms, gyro_range=self.gyro_range,
                            action_clip=self.action_clip).schema  # fmt: skip

    def check_layout(self, dim_names: list[str], action_names: list[str] | None) -> None:
        """Raise ConfigError unless the mapping yields exactly these dimensions (any order)."""
        for what, have, want in (
            ("observation", self.dim_names, dim_names),
            ("action", self.action_names, action_names or []),
        ):
            missing = [n for n in want if n not in have]
            extra = [n for n in have if n not in want]
            if missing or extra:
                raise ConfigError(
                    f"{self.source}: the {what} mapping does not match the checkpoint: missing "
                    f"{missing[:6]}{' ...' if len(missing) > 6 else ''} ({len(missing)}), unknown "
                    f"{extra[:6]}{' ...' if len(extra) > 6 else ''} ({len(extra)}); add an entry "
                    f"under '{what}:' for each missing name (see 'rapt info CKPT' for the names)"
                )


def _expand(
    pattern: str | list, joints: list[str] | None, where: str
) -> tuple[list[str], list[str | None] | None]:
    """The names a pattern expands to, and the joint of each (None without ``{joint}``)."""
    if isinstance(pattern, list):
        return [str(p) for p in pattern], None
    if not isinstance(pattern, str):
        raise ConfigError(f"{where}.names={pattern!r}; give a list of names or a pattern string")
    if "{joint}" in pattern:
        if not joints:
            raise ConfigError(
                f"{where}.names={pattern!r} uses {{joint}} but the mapping has no "
                "'joints:' list; add 'joints: [name, ...]' at the top level or in this entry"
            )
        return [pattern.replace("{joint}", j) for j in joints], list(joints)
    if "{axis}" in pattern:
        return [pattern.replace("{axis}", a) for a in "xyz"], None
    return [pattern], None


def _limits(value: Any, n: int, key: str, where: str) -> list[tuple[float | None, float | None]]:
    """``[lo, hi]`` for all ``n`` names, or one pair (or null) per name."""

    def pair(v: Any) -> tuple[float | None, float | None]:
        if v is None:
            return (None, None)
        if (
            isinstance(v, list | tuple)
            and len(v) == 2
            and all(x is None or isinstance(x, int | float) for x in v)
        ):
            lo, hi = (None if x is None else float(x) for x in v)
            if lo is not None and hi is not None and not lo < hi:
                raise ConfigError(f"{where}.{key}: lo={lo} is not below hi={hi}; swap them")
            return (lo, hi)
        raise ConfigError(
            f"{where}.{key}={v!r}; write [lo, hi] (null for an open side), or one such pair per name"
        )

    if isinstance(value, list) and any(isinstance(v, list) for v in value):
        if len(value) != n:
            raise ConfigError(
                f"{where}.{key} has {len(value)} pairs for {n} names; give one per name"
            )
        return [pair(v) for v in value]
    return [pair(value)] * n


def _group(value: Any, n: int, where: str) -> str | list[str] | None:
    if value is None:
        return value
    if isinstance(value, str) or (
        isinstance(value, list) and len(value) == n and all(isinstance(g, str) for g in value)
    ):
        bad = [g for g in ([value] if isinstance(value, str) else value) if g not in BODY_PARTS]
        if bad:
            raise ConfigError(
                f"{where}.group: {bad[0]!r} is not a body part; choose one of "
                f"{', '.join(BODY_PARTS)} (docs/core.md, 'Body parts')"
            )
        return value if isinstance(value, str) else list(value)
    raise ConfigError(
        f"{where}.group={value!r}; give one body-part name, or a list of {n} (one per name)"
    )


def _role(d: dict, fields: list[str], convert: str, joints: list[str] | None, where: str) -> str:
    kind = d.get("kind")
    if kind is not None:
        if kind not in KINDS:
            raise ConfigError(f"{where}.kind={kind!r}; choose one of {sorted(set(KINDS))}")
        return KINDS[kind]
    if convert.startswith("gravity"):
        return "gravity"
    last = re.sub(r"\[.*?\]", "", fields[0]).rsplit(".", 1)[-1] if len(fields) == 1 else ""
    if joints is not None and last in _JOINT_FIELD_ROLES:
        return _JOINT_FIELD_ROLES[last]
    return _FIELD_ROLES.get(last, "other")


def _index(value: Any, where: str) -> list[int] | None:
    if value is None:
        return None
    if isinstance(value, int):
        return [value]
    if isinstance(value, str):
        m = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", value)
        if not m or int(m[1]) > int(m[2]):
            raise ConfigError(
                f"{where}.index={value!r}; write a range 'a-b' (e.g. '0-28') or a list"
            )
        return list(range(int(m[1]), int(m[2]) + 1))
    if isinstance(value, list) and all(isinstance(v, int) for v in value):
        return list(value)
    raise ConfigError(f"{where}.index={value!r}; write a range 'a-b' or a list of integers")


def _vector(value: Any, n: int, key: str, where: str) -> np.ndarray | float:
    if isinstance(value, str):
        if value not in _NAMED_OFFSETS:
            raise ConfigError(
                f"{where}.{key}={value!r}; known names: {sorted(_NAMED_OFFSETS)} "
                "or give a number or a list"
            )
        value = _NAMED_OFFSETS[value]
    if isinstance(value, int | float):
        return float(value)
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size != n:
        raise ConfigError(
            f"{where}.{key} has {arr.size} values for {n} names; give one per name "
            "or a single number"
        )
    return arr


def _source(d: Any, joints: list[str] | None, where: str) -> Source:
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping with names, topic and field; got {d!r}")
    unknown = set(d) - _SOURCE_KEYS
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(unknown)}; valid: {sorted(_SOURCE_KEYS)}"
        )
    if "names" not in d:
        raise ConfigError(f"{where}: missing 'names:'")
    # a CSV log has no topics: without 'topic:' the entry reads the columns named by 'field(s):',
    # or by 'names:' when no field is given; reading a bag or MCAP refuses such an entry
    if "topic" not in d and "field" not in d and "fields" not in d:
        d = {**d, "fields": d["names"] if isinstance(d["names"], list) else None}
        if d["fields"] is None:
            d.pop("fields")
            d["field"] = "{csv}"  # placeholder: the expanded names are the columns (below)
    if ("field" in d) == ("fields" in d):
        raise ConfigError(f"{where}: give exactly one of 'field:' (one path) or 'fields:' (a list)")
    own_joints = d.get("joints")
    if own_joints is not None and not (
        isinstance(own_joints, list) and own_joints and all(isinstance(j, str) for j in own_joints)
    ):
        raise ConfigError(f"{where}.joints={own_joints!r}; give a list of joint names")
    if own_joints is not None and "index" in d:
        raise ConfigError(f"{where}: give 'joints:' (select by name) or 'index:', not both")
    names, name_joints = _expand(d["names"], own_joints or joints, where)
    if own_joints is not None:
        if len(names) != len(own_joints):
            raise ConfigError(
                f"{where}: joints lists {len(own_joints)} joints for {len(names)} names; "
                "use names: prefix_{joint} or one name per joint"
            )
        name_joints = list(own_joints)
    fields = [d["field"]] if "field" in d else d["fields"]
    if fields == ["{csv}"]:
        fields = list(names)
    if not isinstance(fields, list) or not all(isinstance(f, str) and f for f in fields):
        raise ConfigError(
            f"{where}: 'fields' must be a list of paths such as linear.x; got {fields!r}"
        )
    convert = d.get("convert", "none")
    if "fields" in d and convert == "none" and len(fields) > len(names):
        raise ConfigError(
            f"{where}: {len(fields)} fields for {len(names)} names; give one name per value (each "
            "field gives at least one; a nested message such as angular_velocity gives its "
            "components)"
        )
    if convert not in CONVERSIONS:
        raise ConfigError(f"{where}.convert={convert!r}; choose one of {list(CONVERSIONS)}")
    if convert != "none" and len(names) != 3:
        raise ConfigError(f"{where}: convert {convert} gives 3 values; name 3 dimensions")
    lag = d.get("lag", 0)
    if not isinstance(lag, int) or lag < 0:
        raise ConfigError(f"{where}.lag={lag!r}; must be a whole number of monitor steps >= 0")
    index = _index(d.get("index"), where)
    if index is not None and len(index) != len(names):
        raise ConfigError(f"{where}: index selects {len(index)} elements for {len(names)} names")
    stamp = d.get("stamp")
    if stamp is not None and not (isinstance(stamp, str) and stamp):
        raise ConfigError(f"{where}.stamp={stamp!r}; give a path such as header.stamp, or 'log'")
    return Source(
        names=names,
        topic=str(d.get("topic") or ""),
        fields=fields,
        index=index,
        joints=list(own_joints) if own_joints is not None else None,
        scale=_vector(d.get("scale", 1.0), len(names), "scale", where),
        offset=_vector(d.get("offset", 0.0), len(names), "offset", where),
        convert=convert,
        lag=lag,
        stamp=stamp,
        role=_role(d, fields, convert, own_joints, where),
        group=_group(d.get("group"), len(names), where),
        envelope=None
        if d.get("envelope") is None
        else _limits(d["envelope"], len(names), "envelope", where),
        unit=None if d.get("unit") is None else str(d["unit"]),
        name_joints=name_joints,
        where=where,
    )


def _envelope_map(value: Any, source: str) -> dict[str, tuple[float | None, float | None]]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(f"{source}: 'envelope:' must map names to [lo, hi]; got {value!r}")
    return {str(k): _limits(v, 1, f"envelope.{k}", source)[0] for k, v in value.items()}


def _urdf_path(value: Any, source: str) -> str | None:
    """``urdf:``, relative to the mapping file's folder; it must exist."""
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{source}: urdf={value!r}; give the path of the robot's URDF or MJCF")
    p = Path(value).expanduser()
    if not p.is_absolute() and Path(source).is_file():
        p = Path(source).parent / p
    if not p.is_file():
        raise ConfigError(f"{source}: urdf: {value} not found (looked for {p}); give the path "
                          "of the robot's URDF or MJCF, absolute or relative to the mapping")
    return str(p)


def _positive_key(d: dict, key: str, source: str) -> float | None:
    v = d.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
        raise ConfigError(f"{source}: {key}={v!r}; give a positive number (gyro_range in rad/s, "
                          "e.g. 34.9 for +-2000 deg/s; action_clip in the policy's units)")
    return float(v)


def mapping_from_dict(d: Any, source: str = "<mapping>") -> Mapping:
    """Validate a mapping structure; errors name ``source`` and the key."""
    if not isinstance(d, dict):
        raise ConfigError(f"{source}: the mapping must be a YAML mapping with 'observation:'")
    unknown = set(d) - _TOP_KEYS
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {sorted(unknown)}; valid: {sorted(_TOP_KEYS)}")
    joints = d.get("joints")
    if joints is not None and not (
        isinstance(joints, list) and all(isinstance(j, str) for j in joints)
    ):
        raise ConfigError(f"{source}: 'joints' must be a list of joint names; got {joints!r}")
    obs = d.get("observation")
    if not isinstance(obs, list) or not obs:
        raise ConfigError(f"{source}: 'observation:' must be a non-empty list of sources")
    act = d.get("action") or []
    if not isinstance(act, list):
        raise ConfigError(f"{source}: 'action:' must be a list of sources")
    m = Mapping(
        observation=[_source(s, joints, f"{source}: observation[{i}]") for i, s in enumerate(obs)],
        action=[_source(s, joints, f"{source}: action[{i}]") for i, s in enumerate(act)],
        rate_hz=None if d.get("rate_hz") is None else float(d["rate_hz"]),
        max_gap_ms=None if d.get("max_gap_ms") is None else float(d["max_gap_ms"]),
        min_segment_steps=int(d.get("min_segment_steps", 10)),
        clock=d.get("clock", "header"),
        envelope=_envelope_map(d.get("envelope"), source),
        urdf=_urdf_path(d.get("urdf"), source),
        gyro_range=_positive_key(d, "gyro_range", source),
        action_clip=_positive_key(d, "action_clip", source),
        time_column=None if d.get("time_column") is None else str(d["time_column"]),
        time_unit=None if d.get("time_unit") is None else str(d["time_unit"]),
        source=source,
    )
    if m.time_unit is not None and m.time_unit not in TIME_UNITS:
        raise ConfigError(
            f"{source}: time_unit={m.time_unit!r}; choose one of {list(TIME_UNITS)} (the unit of "
            "the CSV log's time column)"
        )
    if m.clock not in CLOCKS:
        raise ConfigError(f"{source}: clock={m.clock!r}; choose one of {list(CLOCKS)}")
    unknown_env = sorted(set(m.envelope) - set(m.dim_names))
    if unknown_env:
        raise ConfigError(
            f"{source}: envelope names {unknown_env[:5]} that are not observation names; "
            "fix the names under 'envelope:'"
        )
    if m.rate_hz is not None and not m.rate_hz > 0:
        raise ConfigError(f"{source}: rate_hz={m.rate_hz}; must be > 0 (e.g. 50)")
    if m.max_gap_ms is not None and not m.max_gap_ms > 0:
        raise ConfigError(f"{source}: max_gap_ms={m.max_gap_ms}; must be > 0 (e.g. 40)")
    for what, names in (("observation", m.dim_names), ("action", m.action_names)):
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"{source}: {what} names repeated: {dup[:5]}; each name once")
    return m


def load_mapping(path: str | os.PathLike | dict | Mapping) -> Mapping:
    """A :class:`Mapping` from a YAML file, a dict, a Mapping, or the built-in name ``g1``."""
    if isinstance(path, Mapping):
        return path
    if isinstance(path, dict):
        return mapping_from_dict(path)
    if str(path) in ("g1", "unitree_g1", "g1_lowstate"):
        from rapt.robot_io.unitree import g1_mapping

        return g1_mapping()
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"mapping file {p} not found; give a YAML file or the built-in 'g1'")
    import yaml

    try:
        d = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML ({exc}); check the indentation") from exc
    return mapping_from_dict(d, source=str(p))
