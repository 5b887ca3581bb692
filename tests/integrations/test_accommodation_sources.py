"""The physical checks name the sensor channels a substitution takes, and their source by role."""

from __future__ import annotations

from rapt.channels import ChannelSchema, ChannelSpec
from rapt.integrations.accommodation import SOURCE_BY_ROLE, channels_named
from rapt.monitor.substitute import ResponsePolicy, SubstitutionConfig


def _schema() -> ChannelSchema:
    specs = [ChannelSpec(f"gyro_{a}", "gyro", axis=a, group="imu") for a in "xyz"]
    specs += [ChannelSpec(f"grav_{a}", "gravity", axis=a, group="imu") for a in "xyz"]
    for j in ("left_knee", "right_knee", "left_hip"):
        specs += [ChannelSpec(f"q_{j}", "joint_pos", joint=j), ChannelSpec(f"dq_{j}", "joint_vel", joint=j)]
    return ChannelSchema(tuple(specs), source="test")


def test_checks_name_the_imu_on_a_tilt_jump_or_a_gyro_offset_and_nothing_on_quiet_checks():
    s, p = _schema(), ResponsePolicy()
    imu = ["gyro_x", "gyro_y", "gyro_z", "grav_x", "grav_y", "grav_z"]
    assert channels_named({"imu": {"jump": 6.0, "isolation": 3.0}}, s, p) == imu
    assert channels_named({"imu": {"gyro_offset": 0.3}}, s, p) == imu
    quiet = {"imu": {"jump": 1.5, "isolation": 3.0, "gyro_offset": 0.02},
             "position_velocity": {"coordinates": [{"name": "left_hip", "jump": 1.2, "isolation": 1.0}]}}
    assert channels_named(quiet, s, p) == [] and channels_named(None, s, p) == []


def test_checks_name_a_swapped_pair_a_jumping_joint_and_frozen_channels():
    s, p = _schema(), ResponsePolicy()
    pv = {"swap": {"pair": ["left_knee", "right_knee"], "size": 9.0},
          "coordinates": [{"name": "left_hip", "jump": 7.0, "isolation": 4.0}]}
    got = channels_named({"position_velocity": pv, "frozen": [{"name": "grav_z", "steps": 30}]}, s, p)
    assert got == ["q_left_knee", "dq_left_knee", "q_right_knee", "dq_right_knee", "q_left_hip",
                   "dq_left_hip", "grav_z"]


def test_the_documented_sources_are_the_substitution_defaults():
    """SOURCE_BY_ROLE says what SubstitutionConfig does: estimate_roles from the estimate."""
    cfg = SubstitutionConfig()
    for role in cfg.roles:
        assert SOURCE_BY_ROLE[role] == ("estimate" if role in cfg.estimate_roles else "prediction")
