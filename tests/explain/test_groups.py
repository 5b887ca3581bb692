"""Attribution groups and signal kinds come from the channel schema, never from channel names."""

from __future__ import annotations

import pytest

from rapt.channels import BODY_PARTS, ChannelSchema, ChannelSpec
from rapt.explain import GROUPS, group_of
from rapt.explain.groups import channel_groups, describe, signal_kind

# What groups.py inferred from a G1 name before the schema was the only source (kept here as the
# reference the declared schema must reproduce). The waist joints were called "waist"; they are
# the body part "torso" now, the only rename.
_LEG, _ARM = ("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist")


def _group_by_name(n: str) -> str:
    if n.startswith("cmd_"):
        return "command"
    if n.startswith("act_"):
        return "actions"
    if n.startswith(("base_ang_vel", "proj_grav")):
        return "imu"
    if "waist" in n:
        return "torso"
    if any(w in n for w in _LEG):
        return "legs"
    if any(w in n for w in _ARM):
        return "arms"
    return "other"


def _kind_by_name(n: str) -> str:
    for prefix, kind in (("q_", "position"), ("dq_", "velocity"), ("act_", "action"),
                         ("base_ang_vel", "gyro"), ("proj_grav", "gravity"), ("cmd_", "command")):
        if n.startswith(prefix):
            return kind
    return "other"


def test_g1_schema_gives_the_groups_and_kinds_of_all_96_channels():
    """The G1 simulator's declared schema groups its 96 channels exactly as the G1 names did
    (legs, torso, arms, imu, command, actions) and gives the same signal kinds."""
    pytest.importorskip("mujoco")
    from rapt.sim.sensors import channel_schema

    schema = channel_schema("velocity")
    assert len(schema) == 96
    got = {c.name: (group_of(c), signal_kind(c)) for c in schema.channels}
    want = {n: (_group_by_name(n), _kind_by_name(n)) for n in schema.names}
    assert got == want
    assert {g for g, _ in got.values()} == {"legs", "torso", "arms", "imu", "command", "actions"}
    assert {c.body_part for c in schema.channels} <= set(BODY_PARTS)


def test_g1_mapping_declares_the_simulator_body_parts():
    """The built-in G1 log mapping declares the same body part per channel as the simulator."""
    pytest.importorskip("mujoco")
    from rapt.robot_io.unitree import g1_mapping
    from rapt.sim.sensors import channel_schema

    got, want = g1_mapping().channel_schema(), channel_schema("velocity")
    assert [c.group for c in got.channels] == [c.group for c in want.channels]


def test_undeclared_channels_are_unknown_whatever_their_names():
    """A schema-less log named like the G1 gets ``unknown`` / ``other``, never a name guess."""
    names = ["q_left_knee", "dq_waist_yaw", "act_right_elbow", "base_ang_vel_x", "cmd_vx", "x0"]
    schema = ChannelSchema.unknown(names)
    assert channel_groups(schema) == ["unknown"] * len(names)
    assert {signal_kind(c) for c in schema.channels} == {"other"}
    assert all(describe(c)["side"] is None and c.joint is None for c in schema.channels)
    # the action inputs of a forward-dynamics monitor are actions by construction
    assert channel_groups(schema, extra=2)[-2:] == ["actions", "actions"]


def test_a_role_map_gives_groups_to_any_names():
    """Names that say nothing get their groups from a user's role map."""
    roles = {"enc_3": {"role": "joint_pos", "joint": "left_knee", "group": "left_leg"},
             "enc_9": {"role": "joint_vel", "joint": "waist_yaw", "group": "torso"},
             "w_a": {"role": "gyro", "axis": "x"}, "sp": "command",
             "u_3": "last_action"}  # fmt: skip
    schema = ChannelSchema.from_role_map(list(roles) + ["misc"], roles, "test role map")
    assert channel_groups(schema) == ["legs", "torso", "imu", "command", "actions", "unknown"]
    knee = describe(schema["enc_3"])
    assert knee == {"group": "legs", "body_part": "left_leg", "side": "left", "kind": "position",
                    "joint": "left_knee"}  # fmt: skip


def test_every_group_is_in_the_vocabulary():
    """Any declarable channel lands in one of GROUPS."""
    for part in BODY_PARTS:
        for role in ("joint_pos", "gyro", "command", "last_action", "other"):
            assert group_of(ChannelSpec("c", role, group=part)) in GROUPS
