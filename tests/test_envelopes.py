"""Declared envelopes from the robot's description: URDF and MJCF joint limits matched to channels
by joint name, sensor ranges, the G1's schema, and errors that name the file and the fix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapt.channels import ChannelSchema, ChannelSpec
from rapt.envelopes import (
    TYPICAL_GYRO_RANGE,
    apply_limits,
    read_limits,
    read_mjcf,
    read_urdf,
)
from rapt.errors import ConfigError

pytest.importorskip("urdf_parser_py")

TINY_URDF = """<?xml version="1.0" encoding="utf-8"?>
<robot name="tiny">
  <link name="base"/><link name="thigh"/><link name="shin"/><link name="wheel"/>
  <joint name="hip_joint" type="revolute">
    <parent link="base"/><child link="thigh"/>
    <limit lower="-1.5" upper="0.5" effort="40" velocity="12"/>
  </joint>
  <joint name="knee" type="revolute">
    <parent link="thigh"/><child link="shin"/>
    <limit lower="0.0" upper="2.5" effort="60" velocity="8"/>
  </joint>
  <joint name="wheel_joint" type="continuous">
    <parent link="shin"/><child link="wheel"/>
    <limit effort="5" velocity="30"/>
  </joint>
  <joint name="fixed_joint" type="fixed"><parent link="base"/><child link="wheel"/></joint>
</robot>
"""


def _tiny(tmp_path):
    p = tmp_path / "tiny.urdf"
    p.write_text(TINY_URDF)
    return p


def _schema():
    return ChannelSchema((
        ChannelSpec("gyro_x", "gyro", axis="x"),
        ChannelSpec("q_hip", "joint_pos", joint="hip"),          # URDF says hip_joint
        ChannelSpec("q_knee", "joint_pos", joint="knee"),
        ChannelSpec("q_wheel", "joint_pos", joint="wheel"),      # continuous: no position limit
        ChannelSpec("dq_wheel", "joint_vel", joint="wheel_joint"),
        ChannelSpec("tau_knee", "joint_torque", joint="knee"),
        ChannelSpec("act_hip", "last_action", joint="hip"),
        ChannelSpec("battery", "other"),
    ), source="test")  # fmt: skip


def test_tiny_urdf_limits_are_read_per_joint(tmp_path):
    """Revolute joints give all four limits, the continuous one only velocity and effort, the
    fixed one nothing."""
    lim = read_urdf(_tiny(tmp_path))
    assert set(lim.joints) == {"hip_joint", "knee", "wheel_joint"}
    hip = lim.joints["hip_joint"]
    assert (hip.lower, hip.upper, hip.velocity, hip.effort) == (-1.5, 0.5, 12.0, 40.0)
    wheel = lim.joints["wheel_joint"]
    assert (wheel.lower, wheel.upper, wheel.velocity, wheel.effort) == (None, None, 30.0, 5.0)
    assert lim.find("hip") == ("hip_joint", hip) and lim.find("wheel_joint")[0] == "wheel_joint"
    assert lim.find("knee_joint")[0] == "knee" and lim.find("ankle") is None


def test_the_schema_gets_position_velocity_effort_and_sensor_envelopes(tmp_path):
    """Matched by joint name (the _joint suffix tolerated either way), position limits shifted
    by the channel's offset, velocity and effort symmetric, gyro and last action from the
    declared sensor range and action clip; an undeclared position limit stays undeclared."""
    got = apply_limits(_schema(), read_limits(_tiny(tmp_path)), offsets={"hip": 0.25},
                       gyro_range=TYPICAL_GYRO_RANGE, action_clip=100.0)  # fmt: skip
    s = got.schema
    assert (s["q_hip"].lo, s["q_hip"].hi) == (-1.75, 0.25)
    assert (s["q_knee"].lo, s["q_knee"].hi) == (0.0, 2.5)
    assert not s["q_wheel"].has_envelope and got.unmatched == ["q_wheel"]
    assert (s["dq_wheel"].lo, s["dq_wheel"].hi) == (-30.0, 30.0)
    assert (s["tau_knee"].lo, s["tau_knee"].hi) == (-60.0, 60.0)
    assert s["gyro_x"].hi == pytest.approx(math.radians(2000)) and s["gyro_x"].lo == -s["gyro_x"].hi
    assert (s["act_hip"].lo, s["act_hip"].hi) == (-100.0, 100.0)
    assert not s["battery"].has_envelope
    assert sorted(got.filled) == ["act_hip", "dq_wheel", "gyro_x", "q_hip", "q_knee", "tau_knee"]


def test_the_schema_method_reads_the_file(tmp_path):
    s = _schema().with_robot_limits(_tiny(tmp_path), gyro_range=10.0)
    assert (s["q_knee"].lo, s["q_knee"].hi, s["gyro_x"].hi) == (0.0, 2.5, 10.0)
    assert not s["act_hip"].has_envelope  # no action clip given


def test_declared_limits_are_kept_unless_overwritten_and_scaled_channels_convert(tmp_path):
    base = ChannelSchema((ChannelSpec("q_knee", "joint_pos", joint="knee", lo=0.1, hi=1.0),
                          ChannelSpec("dq_knee_deg", "joint_vel", joint="knee")), source="t")  # fmt: skip
    lim = read_urdf(_tiny(tmp_path))
    kept = apply_limits(base, lim, transforms={"dq_knee_deg": (0.0, 180 / math.pi)}).schema
    assert (kept["q_knee"].lo, kept["q_knee"].hi) == (0.1, 1.0)
    assert kept["dq_knee_deg"].hi == pytest.approx(8 * 180 / math.pi)
    over = apply_limits(base, lim, overwrite=True).schema
    assert (over["q_knee"].lo, over["q_knee"].hi) == (0.0, 2.5)


def test_a_channel_without_joint_is_matched_by_its_name_ending(tmp_path):
    base = ChannelSchema((ChannelSpec("pos_hip", "joint_pos"),
                          ChannelSpec("vel_wheel", "joint_vel")), source="t")  # fmt: skip
    s = apply_limits(base, read_urdf(_tiny(tmp_path))).schema
    assert (s["pos_hip"].lo, s["vel_wheel"].hi) == (-1.5, 30.0)


def test_bad_descriptions_name_the_file_and_the_fix(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text(TINY_URDF.replace(' effort="40"', ""))
    with pytest.raises(ConfigError, match="bad.urdf.*effort"):
        read_urdf(p)
    p.write_text("<robot name='x'><joint")
    with pytest.raises(ConfigError, match="bad.urdf: not a valid URDF"):
        read_urdf(p)
    other = tmp_path / "notes.xml"
    other.write_text("<notes/>")
    with pytest.raises(ConfigError, match="neither a URDF"):
        read_limits(other)
    with pytest.raises(ConfigError, match="cannot read"):
        read_limits(tmp_path / "missing.urdf")
    # joint channels that name no joint of the description: say which and how to fix it
    base = ChannelSchema((ChannelSpec("q_a", "joint_pos", joint="FR_hip"),), source="t")
    with pytest.raises(ConfigError, match="none of the 1 joint channels.*FR_hip.*joint:"):
        apply_limits(base, read_urdf(_tiny(tmp_path)))
    with pytest.raises(ConfigError, match="gyro_range"):
        apply_limits(base, None, gyro_range=-1.0)


def test_mjcf_joint_ranges_and_actuator_limits(tmp_path):
    pytest.importorskip("mujoco")
    p = tmp_path / "arm.xml"
    p.write_text("""<mujoco><compiler angle="radian"/><worldbody><body name="a">
      <joint name="shoulder" type="hinge" range="-1 2" actuatorfrcrange="-7 7"/>
      <geom size="0.1"/>
      <body name="b"><joint name="elbow_joint" type="hinge"/><geom size="0.1"/></body>
      </body></worldbody>
      <actuator><motor joint="elbow_joint" ctrlrange="-3 3" gear="2"/></actuator></mujoco>""")
    lim = read_limits(p)
    sh, el = lim.joints["shoulder"], lim.joints["elbow_joint"]
    assert (sh.lower, sh.upper, sh.velocity, sh.effort) == (-1.0, 2.0, None, 7.0)
    assert (el.lower, el.upper, el.effort) == (None, None, 6.0)
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>")
    with pytest.raises(ConfigError, match="bad.xml: MuJoCo cannot compile"):
        read_mjcf(bad)


class TestG1:
    @pytest.fixture(autouse=True)
    def _assets(self):
        pytest.importorskip("mujoco")
        from rapt.sim.assets import assets_available, install_hint

        if not assets_available():
            pytest.skip(f"holosoma assets missing; install with: {install_hint()}")

    def test_the_g1_urdf_declares_every_actuated_joint(self):
        """29 joints, e.g. the left hip pitch at [-2.5307, 2.8798] rad, 32 rad/s, 88 N m; joint
        velocity limits between 20 and 37 rad/s."""
        from rapt.sim.assets import robot_urdf
        from rapt.sim.scene import JOINTS

        lim = read_urdf(robot_urdf())
        hp = lim.find("left_hip_pitch")[1]
        assert (hp.lower, hp.upper, hp.velocity, hp.effort) == (-2.5307, 2.8798, 32.0, 88.0)
        found = [lim.find(j) for j in JOINTS]
        assert all(f is not None for f in found)
        vel = np.array([f[1].velocity for f in found])
        assert vel.min() == 20.0 and vel.max() == 37.0

    @pytest.mark.parametrize("task", ["velocity", "dance"])
    def test_the_g1_schema_declares_every_channel(self, task):
        """No channel of the G1's observation falls back to an observed range: joint velocities
        from the URDF, the gyro from its full-scale range, the last action from the policies'
        +-100 clip, joint positions relative to the default pose."""
        from rapt.sim.scene import DEFAULT_POSE, JOINTS
        from rapt.sim.sensors import channel_schema

        s = channel_schema(task)
        assert [c.name for c in s.channels if not c.has_envelope] == []
        k = JOINTS.index("left_knee")
        assert s["q_left_knee"].lo == pytest.approx(-0.087267 - DEFAULT_POSE[k])
        assert (s["dq_left_knee"].lo, s["dq_left_knee"].hi) == (-20.0, 20.0)
        assert s["base_ang_vel_z"].hi == pytest.approx(TYPICAL_GYRO_RANGE)
        assert (s["act_left_knee"].lo, s["act_left_knee"].hi) == (-100.0, 100.0)
