"""Message encodings and standard types: JSON and protobuf MCAP, JointState selected by name."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.errors import ConfigError, DataError
from rapt.robot_io.extract import read_streams
from rapt.robot_io.mapping import mapping_from_dict

N, DT_NS, T0 = 40, 20_000_000, 1_700_000_000 * 10**9

JOINT_STATE = """\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
NAMES = ["wrist", "elbow", "shoulder"]


def _joint_state_mcap(path, reorder_at: int | None = None):
    """A ROS 2 MCAP with sensor_msgs/JointState; from ``reorder_at`` the names come reversed."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        for k in range(N):
            names = NAMES[::-1] if reorder_at is not None and k >= reorder_at else NAMES
            value = {n: 10.0 * i + k for i, n in enumerate(NAMES)}  # wrist k, elbow 10+k, ...
            t = T0 + k * DT_NS
            w.write_message(
                "/joint_states",
                schema,
                {
                    "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""},
                    "name": names,
                    "position": [value[n] for n in names],
                    "velocity": [value[n] / 10 for n in names],
                    "effort": [-value[n] for n in names],
                },
                log_time=t + 3_000_000,  # the recorder got it 3 ms later
                publish_time=t,
            )
        w.finish()


def test_joint_state_entries_are_selected_by_name_in_any_order(tmp_path):
    """joints: [elbow, wrist] picks those entries even when the message reorders its names."""
    p = tmp_path / "js.mcap"
    _joint_state_mcap(p, reorder_at=20)
    m = mapping_from_dict(
        {
            "observation": [
                {
                    "names": "q_{joint}",
                    "topic": "/joint_states",
                    "field": "position",
                    "joints": ["elbow", "wrist"],
                },
                {
                    "names": "tau_{joint}",
                    "topic": "/joint_states",
                    "field": "effort",
                    "joints": ["elbow", "wrist"],
                    "envelope": [-60, 60],
                    "unit": "N m",
                },
            ]
        }  # fmt: skip
    )
    q, tau = read_streams(p, m)
    k = np.arange(N)
    np.testing.assert_array_equal(q.values, np.stack([10.0 + k, 0.0 + k], axis=1))
    np.testing.assert_array_equal(tau.values, -q.values)
    assert q.clock == "header.stamp" and q.times[0] == T0  # header stamp, not log time
    schema = m.channel_schema()
    assert [c.role for c in schema.channels] == ["joint_pos"] * 2 + ["joint_torque"] * 2
    assert schema["tau_elbow"].joint == "elbow" and schema["tau_elbow"].hi == 60.0
    m_kind = mapping_from_dict(
        {
            "observation": [
                {
                    "names": ["e"],
                    "topic": "/joint_states",
                    "field": "effort",
                    "index": [0],
                    "kind": "torque",
                }
            ]
        }  # fmt: skip
    )
    assert m_kind.channel_schema()["e"].role == "joint_torque"


def test_unknown_joint_and_bad_kind_say_what_to_fix(tmp_path):
    """A joint not in the message names the joint and the names it has; a bad kind lists kinds."""
    p = tmp_path / "js.mcap"
    _joint_state_mcap(p)
    m = mapping_from_dict(
        {
            "observation": [
                {
                    "names": "q_{joint}",
                    "topic": "/joint_states",
                    "field": "position",
                    "joints": ["knee"],
                }
            ]
        }  # fmt: skip
    )
    with pytest.raises(DataError, match=r"joints \['knee'\] not in the message's names \['wrist'"):
        read_streams(p, m)
    with pytest.raises(ConfigError, match="kind='torq'; choose one of"):
        mapping_from_dict(
            {"observation": [{"names": ["e"], "topic": "/j", "field": "effort", "kind": "torq"}]}
        )


def test_log_clock_uses_the_recorder_time(tmp_path):
    """clock: log places every message at its log time (3 ms after its header stamp here)."""
    p = tmp_path / "js.mcap"
    _joint_state_mcap(p)
    m = mapping_from_dict(
        {
            "clock": "log",
            "observation": [
                {"names": ["w"], "topic": "/joint_states", "field": "position", "joints": ["wrist"]}
            ],
        }  # fmt: skip
    )
    (s,) = read_streams(p, m)
    assert s.clock == "log" and s.times[0] == T0 + 3_000_000


def test_json_encoded_mcap_decodes(tmp_path):
    """An MCAP with JSON messages (a Foxglove-style recording) maps by key like any message."""
    import json

    from mcap.writer import Writer

    p = tmp_path / "j.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("Imu", "jsonschema", b'{"type": "object"}')
        ch = w.register_channel("/imu", "json", sid)
        for k in range(N):
            msg = {"angular_velocity": {"x": k, "y": 2 * k, "z": -k}, "frame_id": "imu"}
            t = T0 + k * DT_NS
            w.add_message(ch, log_time=t, data=json.dumps(msg).encode(), publish_time=t)
        w.finish()
    m = mapping_from_dict(
        {"observation": [{"names": "w_{axis}", "topic": "/imu", "field": "angular_velocity"}]}
    )
    (s,) = read_streams(p, m)
    np.testing.assert_array_equal(s.values[5], [5, 10, -5])
    assert s.clock == "log"  # no header stamp in these messages


def test_protobuf_mcap_with_its_schema_decodes(tmp_path):
    """A protobuf MCAP (schema in the file) decodes; a nested message gives its components."""
    pytest.importorskip("mcap_protobuf")
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap_protobuf.writer import Writer

    F = descriptor_pb2.FieldDescriptorProto
    fdp = descriptor_pb2.FileDescriptorProto(name="rapt_test_imu.proto", package="rapt_test")
    vec = fdp.message_type.add(name="Vec3")
    for i, n in enumerate("xyz"):
        vec.field.add(name=n, number=i + 1, type=F.TYPE_DOUBLE, label=F.LABEL_OPTIONAL)
    imu = fdp.message_type.add(name="Imu")
    imu.field.add(name="angular_velocity", number=1, type=F.TYPE_MESSAGE,
                  type_name=".rapt_test.Vec3", label=F.LABEL_OPTIONAL)  # fmt: skip
    imu.field.add(name="temperature", number=2, type=F.TYPE_FLOAT, label=F.LABEL_REPEATED)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    Imu = message_factory.GetMessageClass(pool.FindMessageTypeByName("rapt_test.Imu"))
    p = tmp_path / "pb.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        for k in range(N):
            msg = Imu()
            msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = k, -k, 0.5
            msg.temperature.extend([20.0 + k, 30.0])
            w.write_message("/imu", msg, log_time=T0 + k * DT_NS, publish_time=T0 + k * DT_NS)
        w.finish()
    m = mapping_from_dict(
        {
            "observation": [
                {"names": "w_{axis}", "topic": "/imu", "field": "angular_velocity"},
                {"names": ["t1"], "topic": "/imu", "field": "temperature", "index": [1]},
            ]
        }
    )
    w_s, t_s = read_streams(p, m)
    np.testing.assert_array_equal(w_s.values[3], [3, -3, 0.5])
    np.testing.assert_array_equal(t_s.values[:, 0], 30.0)


TWIST = """\
geometry_msgs/Vector3 linear
geometry_msgs/Vector3 angular
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""


def test_nested_messages_in_fields_give_all_their_components(tmp_path):
    """fields: [linear, angular] of a Twist gives 6 values; a wrong name count says so."""
    from mcap_ros2.writer import Writer

    p = tmp_path / "tw.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("geometry_msgs/msg/Twist", TWIST)
        for k in range(N):
            msg = {"linear": {"x": k, "y": 1, "z": 2}, "angular": {"x": 3, "y": 4, "z": 5}}
            w.write_message("/cmd", schema, msg, log_time=T0 + k * DT_NS, publish_time=T0)
        w.finish()
    names = ["vx", "vy", "vz", "wx", "wy", "wz"]
    m = mapping_from_dict(
        {"observation": [{"names": names, "topic": "/cmd", "fields": ["linear", "angular"]}]}
    )
    (s,) = read_streams(p, m)
    np.testing.assert_array_equal(s.values[7], [7, 1, 2, 3, 4, 5])
    m = mapping_from_dict(
        {"observation": [{"names": names[:5], "topic": "/cmd", "fields": ["linear", "angular"]}]}
    )
    with pytest.raises(DataError, match="gives 6 values for 5 names; fix 'index:' or 'names:'"):
        read_streams(p, m)
