"""Attribution groups and signal kinds of channels, read from their declared schema only.

What a channel is comes from its :class:`rapt.channels.ChannelSpec` (role and body part), never
from its name: a log with other names but the same declared schema gets the same groups, and a
channel nothing was declared for is ``unknown`` / ``other``, never a guess.

The attribution group of a channel (saliency shares, evidence signatures, the diagnosis rubric):

* ``actions`` for the policy's last action (role ``last_action``), whatever limb it drives, and for
  the action inputs of a forward-dynamics monitor;
* ``command`` for a command channel (role ``command``);
* otherwise the region of its body part (:func:`rapt.channels.region_of`): ``legs``, ``arms``,
  ``torso``, ``imu``, ``base``, ``head`` or ``unknown``.

For the G1 simulator's schema these are the groups the names suggest (a test checks all 96
channels): ``q_left_knee`` is ``legs``, ``dq_waist_yaw`` ``torso``, ``act_left_hip_roll``
``actions``, ``proj_grav_z`` ``imu``.
"""

from __future__ import annotations

from rapt.channels import REGIONS, ChannelSchema, ChannelSpec

GROUPS: tuple[str, ...] = tuple(dict.fromkeys((*REGIONS, "actions")))
"""Every attribution group: the body-part regions and ``actions``."""

KINDS: dict[str, str] = {
    "joint_pos": "position",
    "joint_vel": "velocity",
    "joint_torque": "torque",
    "last_action": "action",
    "gyro": "gyro",
    "gravity": "gravity",
    "command": "command",
}
"""Role -> signal kind of the evidence signatures; every other role is ``other``."""


def group_of(spec: ChannelSpec) -> str:
    """The attribution group of one declared channel (see the module docstring)."""
    if spec.role == "last_action":
        return "actions"
    if spec.role == "command":
        return "command"
    return spec.region


def signal_kind(spec: ChannelSpec) -> str:
    """position, velocity, torque, action, gyro, gravity, command or other (from the role)."""
    return KINDS.get(spec.role, "other")


def channel_groups(schema: ChannelSchema, extra: int = 0) -> list[str]:
    """The attribution group of each channel of ``schema``, then ``actions`` for ``extra`` action
    input columns (a forward-dynamics monitor's)."""
    return [group_of(c) for c in schema.channels] + ["actions"] * extra


def describe(spec: ChannelSpec) -> dict[str, str | None]:
    """What evidence records of a channel: attribution group, body part, side, kind and joint."""
    return {
        "group": group_of(spec),
        "body_part": spec.body_part,
        "side": spec.side,
        "kind": signal_kind(spec),
        "joint": spec.joint,
    }
