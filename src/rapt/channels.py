"""What each observation channel is: its role, joint, body part and declared envelope.

A :class:`ChannelSchema` is declared once, where the data comes from (the simulator, a log
mapping, or a user's role map), and travels in the checkpoint (``channels.json``). Everything that
needs to know what a channel *means* reads it from here, never from a name prefix:

* the range gate takes the declared envelope (joint limits, command ranges, velocity limits)
  instead of whatever range the calibration data happened to visit;
* diagnosis finds the gyro, gravity, joint position/velocity and command channels by role;
* fault accommodation clamps its predictions into the envelope.

A channel with no declared limit has ``lo``/``hi`` of ``None``; the calibration then falls back to
the observed range for that channel and says so in its report.

Body parts have one vocabulary, :data:`BODY_PARTS`. A channel's ``group`` names one of them; when
it names none, an IMU channel (role ``gyro``, ``gravity``, ``orientation``, ``linear_acc``) is in
``imu``, a ``command`` channel in ``command`` and any other in ``unknown``, never a guess from
its name (:attr:`ChannelSpec.body_part`). Saliency, evidence, drift and diagnosis read it from
here. Each part has a *region* (both legs pool into ``legs``, both arms into ``arms``, every other
part is its own region) and, for a limb, a *side*::

    body part                      region    side
    left_leg / right_leg           legs      left / right
    front_left_leg ... rear_right  legs      left / right   (quadrupeds)
    left_arm / right_arm           arms      left / right
    torso (waist joints)           torso     -
    head, base, imu, command       itself    -
    unknown (nothing declared)     unknown   -
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rapt.errors import ConfigError

Role = Literal[
    "joint_pos", "joint_vel", "joint_torque", "gyro", "gravity", "orientation", "linear_acc",
    "command", "last_action", "other",
]  # fmt: skip
ROLES: tuple[str, ...] = (
    "joint_pos", "joint_vel", "joint_torque", "gyro", "gravity", "orientation", "linear_acc",
    "command", "last_action", "other",
)  # fmt: skip
"""Every channel role. ``other`` is a channel nothing role-specific is done with."""

SCHEMA_VERSION = 1

_PARTS: dict[str, tuple[str, str | None]] = {
    "left_leg": ("legs", "left"), "right_leg": ("legs", "right"),
    "front_left_leg": ("legs", "left"), "front_right_leg": ("legs", "right"),
    "rear_left_leg": ("legs", "left"), "rear_right_leg": ("legs", "right"),
    "left_arm": ("arms", "left"), "right_arm": ("arms", "right"),
    "torso": ("torso", None), "head": ("head", None), "base": ("base", None),
    "imu": ("imu", None), "command": ("command", None), "unknown": ("unknown", None),
}  # fmt: skip
"""Body part -> (region, side): the one body-part vocabulary (see the module docstring)."""
_ROLE_PARTS = {"gyro": "imu", "gravity": "imu", "orientation": "imu", "linear_acc": "imu",
               "command": "command"}  # fmt: skip
"""The body part of a channel of these roles that declares none."""
BODY_PARTS: tuple[str, ...] = tuple(_PARTS)
"""Every body part a channel's ``group`` may name; ``unknown``: nothing declared."""
REGIONS: tuple[str, ...] = tuple(dict.fromkeys(r for r, _ in _PARTS.values()))
"""The regions body parts pool into (``legs``, ``arms``, ``torso``, ...)."""


def region_of(body_part: str | None) -> str:
    """The region of a body part (``left_leg`` -> ``legs``); ``unknown`` for None or ``unknown``."""
    return _PARTS.get(body_part or "unknown", ("unknown", None))[0]


def side_of(body_part: str | None) -> str | None:
    """``left`` / ``right`` for a sided limb, else None."""
    return _PARTS.get(body_part or "unknown", ("unknown", None))[1]


@dataclass(frozen=True)
class ChannelSpec:
    """One observation channel."""

    name: str
    """The dimension name, exactly as in the episodes' ``dim_names``."""
    role: str = "other"
    """What the channel measures; one of :data:`ROLES`."""
    joint: str | None = None
    """The joint a ``joint_*`` or ``last_action`` channel belongs to (e.g. ``left_knee``)."""
    axis: str | None = None
    """The axis of a vector quantity (``x``, ``y``, ``z``, ``w``, or a command key like ``vx``)."""
    group: str | None = None
    """Body part, one of :data:`BODY_PARTS` (``left_leg``, ``torso``, ``imu``, ...); saliency,
    evidence, drift and diagnosis group channels by it. None: ``unknown``."""
    lo: float | None = None
    """Declared lower limit in physical units (None: not declared)."""
    hi: float | None = None
    """Declared upper limit in physical units (None: not declared)."""
    unit: str | None = None
    """Physical unit, for reports (``rad``, ``rad/s``, ``m/s``, ``N m``, ...)."""

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ConfigError(
                f"channel {self.name!r}: role={self.role!r}; choose one of {', '.join(ROLES)}"
            )
        if self.group is not None and self.group not in _PARTS:
            raise ConfigError(
                f"channel {self.name!r}: group={self.group!r} is not a body part; choose one of "
                f"{', '.join(BODY_PARTS)} (a limb by side: left_leg, right_arm, ...), or omit it"
            )
        for side in ("lo", "hi"):
            v = getattr(self, side)
            if v is not None and not math.isfinite(float(v)):
                raise ConfigError(f"channel {self.name!r}: {side}={v!r}; give a finite number or omit it")
        if self.lo is not None and self.hi is not None and not float(self.lo) < float(self.hi):
            raise ConfigError(
                f"channel {self.name!r}: lo={self.lo} is not below hi={self.hi}; swap them or "
                "widen the envelope"
            )

    @property
    def has_envelope(self) -> bool:
        return self.lo is not None and self.hi is not None

    @property
    def body_part(self) -> str:
        """The declared body part; without one ``imu`` for an IMU role, ``command`` for a command,
        else ``unknown``."""
        return self.group or _ROLE_PARTS.get(self.role, "unknown")

    @property
    def region(self) -> str:
        """The body part's region (``legs`` for either leg); see :func:`region_of`."""
        return region_of(self.body_part)

    @property
    def side(self) -> str | None:
        """``left`` / ``right`` for a channel of a sided limb, else None."""
        return side_of(self.body_part)


_SIDE_WORDS = {"left": "right", "right": "left"}
_SIDE_TOKENS = {"L": "R", "R": "L", "FL": "FR", "FR": "FL", "RL": "RR", "RR": "RL", "HL": "HR",
                "HR": "HL", "LF": "RF", "RF": "LF", "LH": "RH", "RH": "LH"}  # fmt: skip
"""Legged-robot side abbreviations (``FL_hip`` on a Unitree, ``LF_HAA`` on an ANYmal, ``hip_L``),
taken only as a whole token between underscores, dots, dashes or the name's ends."""
_WORD_RE = re.compile("|".join(_SIDE_WORDS), re.IGNORECASE)
_TOKEN_RE = re.compile(r"(?<![A-Za-z0-9])(?:" + "|".join(sorted(_SIDE_TOKENS, key=len, reverse=True))
                       + r")(?![A-Za-z0-9])", re.IGNORECASE)  # fmt: skip


def _swap_case(token: str, swapped: str) -> str:
    if token.isupper():
        return swapped.upper()
    return swapped.capitalize() if token[0].isupper() else swapped.lower()


def _swap_sides(name: str) -> str:
    """``name`` naming the other side: every ``left`` / ``right`` swapped (keeping its case);
    in a name without those words, its first side token (:data:`_SIDE_TOKENS`), since a name
    says its side once and a later ``_r`` may be an axis (``hip_r``: roll)."""
    out, n = _WORD_RE.subn(lambda m: _swap_case(m.group(), _SIDE_WORDS[m.group().lower()]), name)
    if n:
        return out
    return _TOKEN_RE.sub(lambda m: _swap_case(m.group(), _SIDE_TOKENS[m.group().upper()]), name, count=1)


_SPEC_KEYS = {f.name for f in fields(ChannelSpec)}


@dataclass(frozen=True)
class ChannelSchema:
    """The ordered channels of one observation layout."""

    channels: tuple[ChannelSpec, ...]
    source: str = "declared"
    """Where the schema was declared (``sim:velocity``, a mapping file, a role-map file)."""
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        names = [c.name for c in self.channels]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"channel schema ({self.source}): duplicate channel names {dup}")

    # ------------------------------------------------------------------ queries
    @property
    def names(self) -> list[str]:
        return [c.name for c in self.channels]

    def __len__(self) -> int:
        return len(self.channels)

    def __getitem__(self, name: str) -> ChannelSpec:
        for c in self.channels:
            if c.name == name:
                return c
        raise KeyError(name)

    def indices(self, role: str, axis: str | None = None) -> np.ndarray:
        """Indices (int64) of the channels with ``role`` (and ``axis``), in schema order."""
        if role not in ROLES:
            raise ConfigError(f"role={role!r}; choose one of {', '.join(ROLES)}")
        idx = [i for i, c in enumerate(self.channels)
               if c.role == role and (axis is None or c.axis == axis)]  # fmt: skip
        return np.asarray(idx, dtype=np.int64)

    def has(self, role: str) -> bool:
        return self.indices(role).size > 0

    def joints(self, role: str) -> dict[str, int]:
        """Joint name -> channel index for the channels of ``role`` that name a joint."""
        return {c.joint: i for i, c in enumerate(self.channels) if c.role == role and c.joint}

    def groups(self) -> dict[str, list[int]]:
        """Body-part group -> channel indices (channels without a group are left out)."""
        out: dict[str, list[int]] = {}
        for i, c in enumerate(self.channels):
            if c.group:
                out.setdefault(c.group, []).append(i)
        return out

    def mirrors(self) -> np.ndarray:
        """(D,) int64: for each channel of a sided limb, the index of the same channel on the
        other side (same role and axis, the mirrored body part, and the joint (else the channel)
        named with ``left`` and ``right`` swapped); -1 where there is none. On a bilateral robot a
        nominal fact about one side's joint (say, that its gait passes the description's limit)
        holds for the other side's too."""
        key = {(c.role, c.axis, c.group, c.joint or c.name): i
               for i, c in enumerate(self.channels) if c.side}  # fmt: skip
        out = np.full(len(self.channels), -1, dtype=np.int64)
        for i, c in enumerate(self.channels):
            if c.side:
                j = key.get((c.role, c.axis, _swap_sides(c.group or ""),
                             _swap_sides(c.joint or c.name)))  # fmt: skip
                out[i] = -1 if j is None or j == i else j
        return out

    def envelope(self) -> tuple[np.ndarray, np.ndarray]:
        """Declared (lo, hi), each (D,) float64, NaN where a channel declares no limit."""
        lo = np.array([np.nan if c.lo is None else float(c.lo) for c in self.channels])
        hi = np.array([np.nan if c.hi is None else float(c.hi) for c in self.channels])
        return lo, hi

    def check_names(self, dim_names: Sequence[str], where: str = "data") -> None:
        """Raise a :class:`ConfigError` unless the schema lists exactly ``dim_names`` in order."""
        if list(dim_names) == self.names:
            return
        missing = [n for n in dim_names if n not in set(self.names)]
        extra = [n for n in self.names if n not in set(dim_names)]
        hint = "declare every channel of the data, in its order"
        if not missing and not extra:
            hint = "the schema lists the same channels in another order; reorder it"
        raise ConfigError(
            f"channel schema ({self.source}) does not match the {where}'s {len(dim_names)} "
            f"channels: missing {missing[:5]}{' ...' if len(missing) > 5 else ''}, "
            f"unknown {extra[:5]}{' ...' if len(extra) > 5 else ''}; {hint}"
        )

    # ------------------------------------------------------------------ building
    def with_envelope(self, limits: Mapping[str, tuple[float | None, float | None]]) -> ChannelSchema:
        """A copy with the limits of the named channels replaced; unknown names are refused."""
        unknown = sorted(set(limits) - set(self.names))
        if unknown:
            raise ConfigError(f"envelope names unknown channels {unknown}; known: {self.names[:8]} ...")
        chans = tuple(
            replace(c, lo=limits[c.name][0], hi=limits[c.name][1]) if c.name in limits else c
            for c in self.channels
        )
        return replace(self, channels=chans)

    def with_robot_limits(self, description: str | Path | Any = None, **kwargs: Any) -> ChannelSchema:
        """A copy with envelopes from the robot's description: ``description`` is a URDF or MJCF
        path or a :class:`rapt.envelopes.RobotLimits` (None: only the sensor ranges); keywords
        (``offsets``, ``gyro_range``, ``action_clip``, ``overwrite``) as in
        :func:`rapt.envelopes.apply_limits`."""
        from rapt.envelopes import RobotLimits, apply_limits, read_limits

        limits = description if isinstance(description, RobotLimits) or description is None \
            else read_limits(description)  # fmt: skip
        return apply_limits(self, limits, **kwargs).schema

    @staticmethod
    def unknown(dim_names: Iterable[str], source: str = "undeclared") -> ChannelSchema:
        """Every channel ``other``, body part ``unknown`` and without limits: nothing role- or
        body-part-specific can run (meaning is never guessed from the names)."""
        return ChannelSchema(tuple(ChannelSpec(str(n)) for n in dim_names), source=source)

    @staticmethod
    def from_role_map(dim_names: Sequence[str], role_map: Mapping[str, Any], source: str) -> ChannelSchema:
        """Build from a user's role map: ``{channel: {role: ..., joint: ..., lo: ..., hi: ...}}``
        (or ``{channel: role}``). Channels the map does not name stay ``other``."""
        unknown = sorted(set(role_map) - set(dim_names))
        if unknown:
            raise ConfigError(f"{source}: names channels not in the data: {unknown[:8]}")
        specs = []
        for n in dim_names:
            entry = role_map.get(n)
            if entry is None:
                specs.append(ChannelSpec(n))
            elif isinstance(entry, str):
                specs.append(ChannelSpec(n, role=entry))
            elif isinstance(entry, Mapping):
                bad = sorted(set(entry) - (_SPEC_KEYS - {"name"}))
                if bad:
                    raise ConfigError(
                        f"{source}: channel {n!r} has unknown keys {bad}; allowed: "
                        f"{sorted(_SPEC_KEYS - {'name'})}"
                    )
                specs.append(ChannelSpec(n, **dict(entry)))
            else:
                raise ConfigError(f"{source}: channel {n!r}: expected a role string or a mapping")
        return ChannelSchema(tuple(specs), source=source)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "source": self.source,
            "notes": list(self.notes),
            "channels": [{k: v for k, v in asdict(c).items() if v is not None} for c in self.channels],
        }

    @staticmethod
    def from_dict(d: Mapping[str, Any], where: str = "channels") -> ChannelSchema:
        if not isinstance(d, Mapping) or "channels" not in d:
            raise ConfigError(f"{where}: expected an object with a 'channels' list")
        bad = sorted(set(d) - {"schema_version", "source", "notes", "channels"})
        if bad:
            raise ConfigError(f"{where}: unknown keys {bad}; allowed: channels, source, notes")
        if d.get("schema_version", SCHEMA_VERSION) != SCHEMA_VERSION:
            raise ConfigError(
                f"{where}: channel schema version {d.get('schema_version')!r}; this rapt reads "
                f"{SCHEMA_VERSION}"
            )
        specs = []
        for i, c in enumerate(d["channels"]):
            if not isinstance(c, Mapping) or "name" not in c:
                raise ConfigError(f"{where}: channels[{i}] needs at least a 'name'")
            extra = sorted(set(c) - _SPEC_KEYS)
            if extra:
                raise ConfigError(
                    f"{where}: channels[{i}] ({c['name']!r}) has unknown keys {extra}; "
                    f"allowed: {sorted(_SPEC_KEYS)}"
                )
            specs.append(ChannelSpec(**dict(c)))
        return ChannelSchema(tuple(specs), source=str(d.get("source", where)),
                             notes=tuple(d.get("notes", ())))  # fmt: skip

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @staticmethod
    def load(path: str | Path) -> ChannelSchema:
        """Read a schema (JSON, or YAML when pyyaml is installed and the name ends in .yaml/.yml).

        A YAML/JSON role map without a ``channels`` list is not a schema; build it with
        :meth:`from_role_map` instead.
        """
        data = read_mapping_file(path, "channel schema")
        return ChannelSchema.from_dict(data, where=str(path))


def read_mapping_file(path: str | Path, what: str) -> dict[str, Any]:
    """A JSON file, or YAML when its name ends in .yaml/.yml, holding a mapping; errors name the
    file, what it should be (``what``: "channel schema", "role map", ...) and the fix."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the {what} ({exc})") from exc
    if p.suffix in (".yaml", ".yml"):
        from rapt._deps import require

        yaml = require("yaml", extra="robot", purpose=f"YAML {what} files")
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{p}: not valid YAML ({exc})") from exc
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p}: not valid JSON ({exc}); or name it .yaml") from exc
    if not isinstance(data, Mapping):
        raise ConfigError(f"{p}: the {what} must be a mapping {{name: ...}}; got {type(data).__name__}")
    return dict(data)


__all__ = ["BODY_PARTS", "REGIONS", "ROLES", "ChannelSchema", "ChannelSpec", "Role", "read_mapping_file",
           "region_of", "side_of"]
