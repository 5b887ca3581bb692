"""The channel schema: declared once, carried by episode files and checkpoints, read by the range
gate; errors name the channel and the fix."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapt.calibrate import GateConfig, fit_calibration
from rapt.channels import ChannelSchema, ChannelSpec
from rapt.errors import CheckpointError, ConfigError


def _schema():
    return ChannelSchema((
        ChannelSpec("q_knee", "joint_pos", joint="knee", group="left_leg", lo=-0.5, hi=2.0, unit="rad"),
        ChannelSpec("dq_knee", "joint_vel", joint="knee", group="left_leg"),
        ChannelSpec("cmd_vx", "command", axis="vx", lo=-1.0, hi=1.0),
    ), source="test")  # fmt: skip


def test_round_trip_keeps_roles_joints_and_envelope():
    s = _schema()
    back = ChannelSchema.from_dict(json.loads(json.dumps(s.to_dict())))
    assert back == s
    lo, hi = back.envelope()
    assert lo[0] == -0.5 and np.isnan(lo[1]) and hi[2] == 1.0
    assert back.joints("joint_pos") == {"knee": 0} and back.indices("command").tolist() == [2]


def test_bad_declarations_name_the_channel_and_the_fix():
    with pytest.raises(ConfigError, match="'q'.*role='joint_position'"):
        ChannelSpec("q", "joint_position")
    with pytest.raises(ConfigError, match="lo=1.0 is not below hi=0.0"):
        ChannelSpec("q", "joint_pos", lo=1.0, hi=0.0)
    with pytest.raises(ConfigError, match="unknown keys \\['limit'\\]"):
        ChannelSchema.from_dict({"channels": [{"name": "q", "limit": 1}]})
    with pytest.raises(ConfigError, match="missing \\['x'\\]"):
        _schema().check_names(["q_knee", "dq_knee", "cmd_vx", "x"])
    with pytest.raises(ConfigError, match="'q'.*group='legs' is not a body part; choose one of"):
        ChannelSpec("q", "joint_pos", group="legs")


def test_body_part_region_and_side_come_from_the_declaration():
    """A declared body part gives its region and side; an undeclared one is ``unknown`` except
    for IMU and command roles, whatever the channel is called."""
    knee = _schema()["q_knee"]
    assert (knee.body_part, knee.region, knee.side) == ("left_leg", "legs", "left")
    assert ChannelSpec("left_knee_pos", "joint_pos").body_part == "unknown"
    assert ChannelSpec("w", "gyro").body_part == "imu" and _schema()["cmd_vx"].body_part == "command"
    assert ChannelSpec("g", "gravity", group="torso").region == "torso"


def test_the_range_gate_uses_the_declared_envelope_not_the_observed_draws():
    """Commands drawn in [-0.3, 0.3] during calibration: a command of 0.8 is within the declared
    envelope and does not alarm; the undeclared velocity channel keeps its observed range."""
    rng = np.random.default_rng(0)
    traces = []
    for _ in range(40):
        obs = np.c_[rng.uniform(0, 1, 200), rng.normal(0, 1, 200), rng.uniform(-0.3, 0.3, 200)]
        traces.append((rng.gamma(2, 1, (200, 3)), obs, np.ones(200, bool)))
    cal = fit_calibration(traces, _schema().names, GateConfig(mode="envelope"),
                          envelope=_schema().envelope())  # fmt: skip
    _, _, rng_risk = cal.risks(np.zeros((1, 3)), np.array([[0.5, 0.0, 0.8]]))
    assert rng_risk[0, 2] < 1.0
    # the declared limits, widened by 10 % of their width for sensor noise and limit compliance
    assert cal.range_lo[0] == pytest.approx(-0.75) and cal.range_hi[2] == pytest.approx(1.2)
    observed = fit_calibration(traces, _schema().names, GateConfig(mode="envelope"))
    _, _, rng_obs = observed.risks(np.zeros((1, 3)), np.array([[0.5, 0.0, 0.8]]))
    assert rng_obs[0, 2] > 1.0  # without the declaration, the draws' range would alarm


def test_episode_files_and_checkpoints_carry_the_schema(tmp_path, dynamics_ckpt):
    from rapt.checkpoint import Checkpoint
    from rapt.data import Episodes
    from rapt.data.synthetic import generate_oscillators

    eps = generate_oscillators(2, 2.0, seed=0)
    schema = ChannelSchema.from_role_map(eps.dim_names, {eps.dim_names[0]: "joint_pos"}, "map")
    eps.channels = schema
    for ext in ("npz", "h5", "parquet"):
        assert Episodes.load(eps.save(tmp_path / f"e.{ext}")).channels == schema
    path = dynamics_ckpt.with_channels(schema).save(tmp_path / "ck")
    assert Checkpoint.load(path).channels == schema
    (path / "channels.json").write_text((path / "channels.json").read_text().replace("joint_pos", "gyro"))
    with pytest.raises(CheckpointError, match="channels.json: SHA-256"):
        Checkpoint.load(path)


def test_mirrors_pair_each_sided_channel_with_the_same_one_on_the_other_side():
    from rapt.channels import ChannelSchema, ChannelSpec

    schema = ChannelSchema((
        ChannelSpec("q_left_knee", "joint_pos", joint="left_knee", group="left_leg"),
        ChannelSpec("q_right_knee", "joint_pos", joint="right_knee", group="right_leg"),
        ChannelSpec("dq_left_knee", "joint_vel", joint="left_knee", group="left_leg"),
        ChannelSpec("q_waist_yaw", "joint_pos", joint="waist_yaw", group="torso"),
        ChannelSpec("LeftElbow", "joint_pos", joint="LeftElbow", group="left_arm"),
        ChannelSpec("RightElbow", "joint_pos", joint="RightElbow", group="right_arm"),
        ChannelSpec("left_thing", "other"),  # no declared side: never paired by its name alone
        ChannelSpec("right_thing", "other"),
    ))  # fmt: skip
    # the right knee's velocity is missing, so the left one has no partner
    assert schema.mirrors().tolist() == [1, 0, -1, -1, 5, 4, -1, -1]


def test_mirrors_pair_a_quadrupeds_legs_by_their_side_abbreviations():
    from rapt.channels import ChannelSchema, ChannelSpec

    schema = ChannelSchema((
        ChannelSpec("FL_calf_pos", "joint_pos", joint="FL_calf_joint", group="front_left_leg"),
        ChannelSpec("FR_calf_pos", "joint_pos", joint="FR_calf_joint", group="front_right_leg"),
        ChannelSpec("RL_calf_pos", "joint_pos", joint="RL_calf_joint", group="rear_left_leg"),
        ChannelSpec("RR_calf_pos", "joint_pos", joint="RR_calf_joint", group="rear_right_leg"),
        ChannelSpec("lf_kfe", "joint_vel", joint="LF_KFE", group="front_left_leg"),
        ChannelSpec("rf_kfe", "joint_vel", joint="RF_KFE", group="front_right_leg"),
        # a name says its side once: a later _r / _R is an axis (roll), not the other side
        ChannelSpec("q_left_hip_r", "joint_pos", joint="left_hip_r", group="left_leg"),
        ChannelSpec("q_right_hip_r", "joint_pos", joint="right_hip_r", group="right_leg"),
        ChannelSpec("L_hip_R", "joint_vel", joint="L_hip_R", group="left_leg"),
        ChannelSpec("R_hip_R", "joint_vel", joint="R_hip_R", group="right_leg"),
        # a front leg is never paired with a rear one, nor an abbreviation inside a word
        ChannelSpec("FLR_x", "joint_vel", joint="FLR_x", group="front_left_leg"),
        ChannelSpec("RLR_x", "joint_vel", joint="RLR_x", group="rear_right_leg"),
    ))  # fmt: skip
    assert schema.mirrors().tolist() == [1, 0, 3, 2, 5, 4, 7, 6, 9, 8, -1, -1]


def test_every_limb_channel_of_the_g1_has_its_mirror():
    pytest.importorskip("mujoco")
    from rapt.sim.sensors import channel_schema

    schema = channel_schema("velocity")
    m = schema.mirrors()
    for i, c in enumerate(schema.channels):
        if c.side:
            j = int(m[i])
            assert j >= 0 and m[j] == i, c.name
            other = schema.channels[j]
            assert (other.role, other.side) == (c.role, {"left": "right", "right": "left"}[c.side])
        else:
            assert m[i] == -1, c.name
