"""Declared channel envelopes from the robot's description: URDF or MJCF joint limits, the
IMU's full-scale range and the policy's action clip.

A range limit the robot declares is a physical bound that holds however long the deployment
runs; an observed range is only what the calibration minutes happened to visit. This module
fills a :class:`rapt.channels.ChannelSchema` from what is declared:

* ``joint_pos`` channels: the joint's ``lower``/``upper`` position limits, shifted by the offset
  the channel subtracts (the G1 observes ``q - default pose``);
* ``joint_vel`` channels: ``+-velocity``; ``joint_torque`` channels: ``+-effort``;
* ``gyro`` channels: ``+-gyro_range`` (the IMU's full-scale range, :data:`TYPICAL_GYRO_RANGE`
  for a typical MEMS IMU at its widest setting);
* ``last_action`` channels: ``+-action_clip`` (the clip the policy applies to its raw output).

Channels are matched to joints by the channel's ``joint`` (a ``_joint`` suffix on either side is
tolerated: the G1's URDF says ``left_knee_joint`` where its channels say ``left_knee``), or, for
a channel with a joint role and no ``joint``, by its name ending in a joint's name.

URDF parser: ``urdf_parser_py``, the ROS project's reference URDF parser. It reads the
specification's ``<limit>`` element strictly (a missing ``effort``/``velocity`` is an error,
as the format says) and needs nothing beyond the standard library's XML parser (it declares lxml
and PyYAML, both small wheels). ``yourdfpy`` pulls ``trimesh[easy]`` (shapely, rtree, embree, a
mesh stack) to read numbers we only need; ``urchin`` is the same kind of mesh-loading library;
pinocchio (``pin``) is a compiled dynamics library of well over 100 MB. MJCF files are compiled
by MuJoCo itself (``jnt_range``, ``jnt_actfrcrange``, actuator force/control ranges); an MJCF
declares no velocity limits.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from rapt.channels import ChannelSchema, read_mapping_file
from rapt.errors import ConfigError

TYPICAL_GYRO_RANGE = math.radians(2000.0)
"""+-2000 deg/s (34.9 rad/s): the widest full-scale setting of common MEMS IMUs (the G1's
default); a gyro reading beyond it is saturated, not a measurement."""


@dataclass(frozen=True)
class JointLimits:
    """One joint's declared limits in the description's units (rad, rad/s, N m; m, m/s, N for a
    prismatic joint). None: not declared."""

    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    effort: float | None = None

    def filled_from(self, other: JointLimits) -> JointLimits:
        """These limits, with the ones this lacks taken from ``other``."""
        pos = (self.lower, self.upper) if self.lower is not None else (other.lower, other.upper)
        return JointLimits(pos[0], pos[1], self.velocity if self.velocity is not None
                           else other.velocity, self.effort if self.effort is not None
                           else other.effort)  # fmt: skip


@dataclass(frozen=True)
class RobotLimits:
    """Declared limits per joint, keyed by the description's joint names."""

    joints: Mapping[str, JointLimits]
    source: str = "robot description"

    def find(self, joint: str) -> tuple[str, JointLimits] | None:
        """The entry for ``joint``, tolerating a ``_joint`` suffix on either name."""
        for name in (joint, f"{joint}_joint", joint.removesuffix("_joint")):
            if name in self.joints:
                return name, self.joints[name]
        return None

    def merged(self, other: RobotLimits) -> RobotLimits:
        """These limits, with what a joint lacks here taken from ``other`` (same names)."""
        out = dict(other.joints)
        for name, lim in self.joints.items():
            out[name] = lim.filled_from(other.joints[name]) if name in other.joints else lim
        return RobotLimits(out, f"{self.source} + {other.source}")


@dataclass(frozen=True)
class EnvelopeResult:
    """:func:`apply_limits`'s schema and what it did, for reports."""

    schema: ChannelSchema
    filled: list[str] = field(default_factory=list)
    """Channels that got a declared envelope here."""
    unmatched: list[str] = field(default_factory=list)
    """Joint channels whose joint the description does not have (or declares no such limit)."""


# ---------------------------------------------------------------------------- readers
def read_limits(path: str | os.PathLike) -> RobotLimits:
    """Joint limits from a URDF or an MJCF file (told apart by the root element)."""
    p = Path(path)
    try:
        head = p.read_bytes()[:4096].decode("utf-8", "replace")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the robot description ({exc}); give a URDF or "
                          "MJCF file") from exc  # fmt: skip
    if "<robot" in head:
        return read_urdf(p)
    if "<mujoco" in head:
        return read_mjcf(p)
    raise ConfigError(f"{p}: neither a URDF (<robot>) nor an MJCF (<mujoco>) file; give the "
                      "robot's .urdf or MuJoCo .xml")  # fmt: skip


def read_urdf(path: str | os.PathLike) -> RobotLimits:
    """Position, velocity and effort limits of every revolute, continuous and prismatic joint.

    A continuous joint has no position limit; a ``<limit>`` without ``lower``/``upper`` (or with
    ``lower >= upper``) declares none either; a velocity or effort of 0 declares none.
    """
    from rapt._deps import require

    require("urdf_parser_py", extra="urdf", purpose="reading URDF joint limits")
    import urdf_parser_py.xml_reflection.core as xml_core
    from urdf_parser_py.urdf import URDF

    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the URDF ({exc})") from exc
    quiet = xml_core.on_error  # the parser prints unknown attributes (e.g. vendor extensions)
    xml_core.on_error = lambda message: None
    try:
        robot = URDF.from_xml_string(text)
    except Exception as exc:  # noqa: BLE001 - XML syntax or URDF schema errors, named below
        detail = " ".join(str(exc).split())
        raise ConfigError(f"{p}: not a valid URDF ({type(exc).__name__}: {detail}); fix the "
                          "element it names (a <limit> needs effort and velocity)") from exc  # fmt: skip
    finally:
        xml_core.on_error = quiet
    joints: dict[str, JointLimits] = {}
    for j in robot.joints:
        if j.type not in ("revolute", "continuous", "prismatic") or j.limit is None:
            continue
        lim = j.limit
        lo, hi = _num(lim.lower), _num(lim.upper)
        if j.type == "continuous" or lo is None or hi is None or not lo < hi:
            lo = hi = None
        joints[j.name] = JointLimits(lo, hi, _positive(lim.velocity), _positive(lim.effort))
    if not joints:
        raise ConfigError(f"{p}: the URDF declares no limits on any movable joint")
    return RobotLimits(joints, source=str(p))


def read_mjcf(path: str | os.PathLike) -> RobotLimits:
    """Joint limits from an MJCF file compiled by MuJoCo (see :func:`limits_from_mjmodel`)."""
    from rapt._deps import require

    mujoco = require("mujoco", extra="sim", purpose="reading MJCF joint limits")
    p = Path(path)
    try:
        model = mujoco.MjModel.from_xml_path(str(p))
    except Exception as exc:  # noqa: BLE001 - MuJoCo's compiler message says what is wrong
        raise ConfigError(f"{p}: MuJoCo cannot compile this MJCF ({exc}); give a model that "
                          "compiles on its own, or its URDF") from exc  # fmt: skip
    return limits_from_mjmodel(model, source=str(p))


def limits_from_mjmodel(model: Any, source: str = "MJCF") -> RobotLimits:
    """Limits of the hinge and slide joints of a compiled ``mujoco.MjModel``.

    Position: ``jnt_range`` where the joint is limited. Effort: the joint's ``actuatorfrcrange``
    where limited, else the force range of an actuator on the joint, else the control range of a
    plain motor (times its gear). MJCF has no velocity limit.
    """
    import mujoco

    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    effort: dict[int, float] = {}
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            continue
        j, gear = int(model.actuator_trnid[a, 0]), abs(float(model.actuator_gear[a, 0]))
        if model.actuator_forcelimited[a]:
            effort[j] = float(abs(model.actuator_forcerange[a]).max())
        elif (model.actuator_ctrllimited[a] and int(model.actuator_biastype[a]) == 0
              and float(model.actuator_gainprm[a, 0]) == 1.0):  # fmt: skip
            effort[j] = float(abs(model.actuator_ctrlrange[a]).max()) * gear
    joints: dict[str, JointLimits] = {}
    for j in range(model.njnt):
        if int(model.jnt_type[j]) not in (hinge, slide):
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        lo = hi = None
        if model.jnt_limited[j] and model.jnt_range[j, 0] < model.jnt_range[j, 1]:
            lo, hi = float(model.jnt_range[j, 0]), float(model.jnt_range[j, 1])
        eff = effort.get(j)
        if model.jnt_actfrclimited[j]:
            eff = float(abs(model.jnt_actfrcrange[j]).max())
        joints[name] = JointLimits(lo, hi, None, _positive(eff))
    return RobotLimits(joints, source=source)


# ---------------------------------------------------------------------------- the schema
def apply_limits(
    schema: ChannelSchema,
    limits: RobotLimits | None = None,
    *,
    offsets: Mapping[str, float] | None = None,
    transforms: Mapping[str, tuple[float, float]] | None = None,
    gyro_range: float | None = None,
    action_clip: float | None = None,
    overwrite: bool = False,
) -> EnvelopeResult:
    """Fill the schema's envelopes from declared limits.

    Args:
        limits: joint limits (:func:`read_limits`); None: only the sensor ranges below.
        offsets: joint (or channel) name -> the value a ``joint_pos`` channel subtracts from the
            joint angle (the default pose, for observations relative to it).
        transforms: channel name -> (offset, scale) of a channel recorded as
            ``(raw - offset) * scale`` (a log mapping's); applied to any role.
        gyro_range: the IMU's full-scale range (rad/s, > 0) for ``gyro`` channels.
        action_clip: the policy's clip of its raw output (> 0) for ``last_action`` channels.
        overwrite: replace limits the schema already declares (default: keep them).
    """
    for name, v in (("gyro_range", gyro_range), ("action_clip", action_clip)):
        if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
            raise ConfigError(f"{name}={v!r}; give a positive number (rad/s for the gyro, the "
                              "policy's output units for the action clip) or leave it out")  # fmt: skip
    offsets, transforms = dict(offsets or {}), dict(transforms or {})
    names = sorted(limits.joints) if limits is not None else []
    filled, unmatched, chans, matched = [], [], [], 0
    for c in schema.channels:
        interval = None
        if c.has_envelope and not overwrite:
            chans.append(c)
            continue
        if c.role in ("joint_pos", "joint_vel", "joint_torque") and limits is not None:
            hit = limits.find(c.joint) if c.joint else _by_name(c.name, names, limits)
            lim = hit[1] if hit else None
            matched += hit is not None
            if c.role == "joint_pos" and lim is not None and lim.lower is not None:
                off = float(offsets.get(c.name, offsets.get(c.joint or "", _joint_offset(
                    offsets, hit[0]))))  # fmt: skip
                interval = (lim.lower - off, lim.upper - off)
            elif c.role == "joint_vel" and lim is not None and lim.velocity is not None:
                interval = (-lim.velocity, lim.velocity)
            elif c.role == "joint_torque" and lim is not None and lim.effort is not None:
                interval = (-lim.effort, lim.effort)
            if interval is None:
                unmatched.append(c.name)
        elif c.role == "gyro" and gyro_range is not None:
            interval = (-float(gyro_range), float(gyro_range))
        elif c.role == "last_action" and action_clip is not None:
            interval = (-float(action_clip), float(action_clip))
        if interval is None:
            chans.append(c)
            continue
        if c.name in transforms:
            off, scale = transforms[c.name]
            a, b = (interval[0] - off) * scale, (interval[1] - off) * scale
            interval = (min(a, b), max(a, b))
        chans.append(replace(c, lo=float(interval[0]), hi=float(interval[1])))
        filled.append(c.name)
    joint_roles = [c for c in schema.channels if c.role in ("joint_pos", "joint_vel", "joint_torque")]
    if limits is not None and joint_roles and not matched \
            and not all(c.has_envelope for c in joint_roles):  # fmt: skip
        example = next(c for c in joint_roles if not c.has_envelope)
        raise ConfigError(
            f"{limits.source}: none of the {len(joint_roles)} joint channels matches a joint of "
            f"the description (e.g. channel {example.name!r}, joint {example.joint!r}; the "
            f"description has {names[:4]}{' ...' if len(names) > 4 else ''}); set each "
            "channel's 'joint:' to the description's joint name (a '_joint' suffix may differ)"
        )
    notes = list(schema.notes)
    what = [limits.source] if limits is not None else []
    what += [f"gyro range +-{gyro_range:g}"] if gyro_range is not None else []
    what += [f"action clip +-{action_clip:g}"] if action_clip is not None else []
    if filled:
        notes.append(f"{len(filled)} envelope(s) from {', '.join(what)}")
    if unmatched:
        notes.append(f"no declared limit in the description for {len(unmatched)} joint channel(s) "
                     f"(e.g. {unmatched[0]})")  # fmt: skip
    out = replace(schema, channels=tuple(chans), notes=tuple(notes))
    return EnvelopeResult(out, filled, unmatched)


def load_schema_options(
    dim_names: list[str],
    base: ChannelSchema | None,
    *,
    schema_file: str | os.PathLike | None = None,
    roles_file: str | os.PathLike | None = None,
    urdf: str | os.PathLike | None = None,
    joint_offsets: str | os.PathLike | Mapping[str, float] | None = None,
    gyro_range: float | None = None,
    action_clip: float | None = None,
) -> ChannelSchema | None:
    """The schema the command line asks for: ``schema_file`` (a schema with a ``channels``
    list) or ``roles_file`` (a role map) over ``dim_names``, else ``base``; then the envelopes
    from ``urdf`` (URDF or MJCF), ``gyro_range`` and ``action_clip``. None: nothing given and
    no base."""
    if schema_file is not None and roles_file is not None:
        raise ConfigError("give --schema (a channel schema) or --roles (a role map), not both")
    schema = base
    if schema_file is not None:
        schema = ChannelSchema.load(schema_file)
        schema.check_names(dim_names, where=f"episodes (for {schema_file})")
    elif roles_file is not None:
        data = read_mapping_file(roles_file, "role map")
        schema = ChannelSchema.from_role_map(dim_names, data, source=str(roles_file))
    if urdf is None and gyro_range is None and action_clip is None:
        if joint_offsets is not None:
            raise ConfigError("--joint-offsets shifts URDF position limits; give --urdf too")
        return schema
    if schema is None:
        raise ConfigError(
            "--urdf, --gyro-range and --action-clip fill the envelopes of channels with a role; "
            "these episodes declare no channel roles: add --roles ROLES.yaml ({channel: {role: "
            "joint_pos, joint: left_knee}, ...}) or --schema SCHEMA.json"
        )
    offsets = joint_offsets
    if isinstance(joint_offsets, str | os.PathLike):
        offsets = read_mapping_file(joint_offsets, "joint offsets")
        bad = {k: v for k, v in offsets.items() if not isinstance(v, int | float)}
        if bad:
            raise ConfigError(f"{joint_offsets}: joint offsets must be numbers; got {bad}")
    limits = read_limits(urdf) if urdf is not None else None
    return apply_limits(schema, limits, offsets=offsets, gyro_range=gyro_range,
                        action_clip=action_clip).schema  # fmt: skip


def undeclared(schema: ChannelSchema) -> list[str]:
    """Names of the channels without a declared envelope."""
    return [c.name for c in schema.channels if not c.has_envelope]


# ---------------------------------------------------------------------------- helpers
def _num(v: Any) -> float | None:
    return None if v is None else float(v)


def _positive(v: Any) -> float | None:
    return float(v) if v is not None and math.isfinite(float(v)) and float(v) > 0 else None


def _joint_offset(offsets: Mapping[str, float], joint: str) -> float:
    for k in (joint, joint.removesuffix("_joint"), f"{joint}_joint"):
        if k in offsets:
            return float(offsets[k])
    return 0.0


def _by_name(channel: str, names: list[str], limits: RobotLimits) -> tuple[str, JointLimits] | None:
    """The joint whose name (with or without ``_joint``) ends the channel name, longest first."""
    best = None
    for n in names:
        for key in {n, n.removesuffix("_joint")}:
            if (channel == key or channel.endswith("_" + key)) and (best is None or len(key) > best[0]):
                best = (len(key), n)
    return (best[1], limits.joints[best[1]]) if best else None


__all__ = [
    "TYPICAL_GYRO_RANGE", "EnvelopeResult", "JointLimits", "RobotLimits", "apply_limits",
    "limits_from_mjmodel", "load_schema_options", "read_limits", "read_mjcf", "read_urdf",
    "undeclared",
]  # fmt: skip
