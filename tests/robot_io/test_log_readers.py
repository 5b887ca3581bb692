"""Real MCAP files and ROS 2 bags with real message schemas are written and read back."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.errors import DataError
from rapt.robot_io.extract import gravity_from_quat, read_streams
from rapt.robot_io.mcap_reader import topic_summary
from rapt.robot_io.messages import encoder, schema_text, short_name
from rapt.robot_io.unitree import (
    ACTION_TOPIC,
    CMD_TOPIC,
    LOWSTATE_TOPIC,
    g1_mapping,
    quat_from_gravity,
)

T, DT_NS = 30, 20_000_000
T0 = 1_000 * 10**9


def _values(seed=0):
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(T, 4)) * 0.1 + np.array([1.0, 0, 0, 0])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return {
        "quat": quat.astype(np.float32),
        "gyro": rng.normal(size=(T, 3)).astype(np.float32),
        "q": rng.normal(size=(T, 35)).astype(np.float32),
        "dq": rng.normal(size=(T, 35)).astype(np.float32),
        "cmd": rng.normal(size=(T, 3)),
        "act": rng.normal(size=(T, 29)).astype(np.float32),
    }


def write_mcap(path, v):
    from mcap.writer import Writer

    types = {
        LOWSTATE_TOPIC: "unitree_hg/msg/LowState",
        CMD_TOPIC: "geometry_msgs/msg/Twist",
        ACTION_TOPIC: "std_msgs/msg/Float32MultiArray",
    }
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        ch, enc = {}, {}
        for topic, full in types.items():
            sid = w.register_schema(short_name(full), "ros2msg", schema_text(full).encode())
            ch[topic], enc[topic] = w.register_channel(topic, "cdr", sid), encoder(full)
        for t in range(T):
            ts = T0 + t * DT_NS
            msg = {
                "imu_state": {
                    "quaternion": v["quat"][t].tolist(),
                    "gyroscope": v["gyro"][t].tolist(),
                },
                "motor_state": [
                    {"q": float(v["q"][t, k]), "dq": float(v["dq"][t, k])} for k in range(35)
                ],
            }
            w.add_message(ch[LOWSTATE_TOPIC], ts, enc[LOWSTATE_TOPIC](msg), ts)
            c = v["cmd"][t]
            w.add_message(
                ch[CMD_TOPIC],
                ts,
                enc[CMD_TOPIC](
                    {
                        "linear": {"x": c[0], "y": c[1], "z": 0.0},
                        "angular": {"x": 0, "y": 0, "z": c[2]},
                    }
                ),
                ts,
            )
            w.add_message(
                ch[ACTION_TOPIC], ts, enc[ACTION_TOPIC]({"data": v["act"][t].tolist()}), ts
            )
        w.finish()
    return path


def write_bag(path, v, storage):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from rapt.robot_io.rosbag_reader import typestore

    ts_ = typestore()
    ty = ts_.types
    plugin = StoragePlugin.SQLITE3 if storage == "db3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {
            LOWSTATE_TOPIC: w.add_connection(
                LOWSTATE_TOPIC, "unitree_hg/msg/LowState", typestore=ts_
            ),
            CMD_TOPIC: w.add_connection(CMD_TOPIC, "geometry_msgs/msg/Twist", typestore=ts_),
            ACTION_TOPIC: w.add_connection(
                ACTION_TOPIC, "std_msgs/msg/Float32MultiArray", typestore=ts_
            ),
        }
        Vec, Tw = ty["geometry_msgs/msg/Vector3"], ty["geometry_msgs/msg/Twist"]
        Arr, Lay = ty["std_msgs/msg/Float32MultiArray"], ty["std_msgs/msg/MultiArrayLayout"]
        Imu, Mot, Low = (
            ty["unitree_hg/msg/IMUState"],
            ty["unitree_hg/msg/MotorState"],
            ty["unitree_hg/msg/LowState"],
        )
        f32 = lambda *x: np.asarray(x, np.float32)  # noqa: E731
        for t in range(T):
            stamp = T0 + t * DT_NS
            motors = [
                Mot(
                    mode=0,
                    q=float(v["q"][t, k]),
                    dq=float(v["dq"][t, k]),
                    ddq=0.0,
                    tau_est=0.0,
                    temperature=np.zeros(2, np.int16),
                    vol=0.0,
                    sensor=np.zeros(2, np.uint32),
                    motorstate=0,
                    reserve=np.zeros(4, np.uint32),
                )
                for k in range(35)
            ]
            imu = Imu(
                quaternion=v["quat"][t],
                gyroscope=v["gyro"][t],
                accelerometer=f32(0, 0, 0),
                rpy=f32(0, 0, 0),
                temperature=0,
            )
            low = Low(
                version=np.zeros(2, np.uint32),
                mode_pr=0,
                mode_machine=0,
                tick=t,
                imu_state=imu,
                motor_state=motors,
                wireless_remote=np.zeros(40, np.uint8),
                reserve=np.zeros(4, np.uint32),
                crc=0,
            )
            c = v["cmd"][t]
            msgs = {
                LOWSTATE_TOPIC: (low, "unitree_hg/msg/LowState"),
                CMD_TOPIC: (
                    Tw(linear=Vec(x=c[0], y=c[1], z=0.0), angular=Vec(x=0.0, y=0.0, z=c[2])),
                    "geometry_msgs/msg/Twist",
                ),
                ACTION_TOPIC: (
                    Arr(layout=Lay(dim=[], data_offset=0), data=v["act"][t]),
                    "std_msgs/msg/Float32MultiArray",
                ),
            }
            for topic, (m, mt) in msgs.items():
                w.write(conns[topic], stamp, ts_.serialize_cdr(m, mt))
    return path


def _check(streams, v):
    """The G1 mapping's streams equal the values written, with the conversions applied."""
    from rapt.robot_io.unitree import G1_DEFAULT_POSE

    by_name = {s.source.names[0]: s for s in streams if s.source.lag == 0}
    np.testing.assert_array_equal(by_name["base_ang_vel_x"].times, T0 + DT_NS * np.arange(T))
    np.testing.assert_allclose(by_name["base_ang_vel_x"].values, v["gyro"], rtol=0, atol=0)
    grav = np.stack([gravity_from_quat(q.astype(np.float64)) for q in v["quat"]])
    np.testing.assert_allclose(by_name["proj_grav_x"].values, grav, atol=1e-6)
    np.testing.assert_allclose(
        by_name["q_left_hip_pitch"].values, v["q"][:, :29] - G1_DEFAULT_POSE, atol=1e-12
    )
    np.testing.assert_array_equal(by_name["dq_left_hip_pitch"].values, v["dq"][:, :29])
    np.testing.assert_allclose(by_name["cmd_vx"].values, v["cmd"])
    np.testing.assert_array_equal(by_name["act_left_hip_pitch"].values, v["act"])


def test_mcap_lowstate_round_trip(tmp_path):
    """A LowState MCAP written with the unitree_hg schema reads back to the same numbers."""
    v = _values()
    p = write_mcap(tmp_path / "log.mcap", v)
    _check(read_streams(p, g1_mapping()), v)
    info = topic_summary(p)
    assert info[LOWSTATE_TOPIC] == {"type": "unitree_hg/LowState", "messages": T}


@pytest.mark.parametrize("storage", ["db3", "mcap"])
def test_ros2_bag_round_trip(tmp_path, storage):
    """A ROS 2 bag (sqlite3 and MCAP storage) written by rosbags reads back like the MCAP file."""
    pytest.importorskip("rosbags")
    v = _values(1)
    bag = write_bag(tmp_path / f"bag_{storage}", v, storage)
    _check(read_streams(bag, g1_mapping()), v)
    if storage == "db3":  # the .db3 file itself is accepted too
        db3 = next(bag.glob("*.db3"))
        _check(read_streams(db3, g1_mapping()), v)


def test_projected_gravity_matches_the_simulator():
    """gravity_from_quat equals the simulator's projected_gravity; quat_from_gravity inverts it."""
    pytest.importorskip("mujoco")
    from rapt.sim._math import projected_gravity

    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        g = projected_gravity(q)
        np.testing.assert_allclose(gravity_from_quat(q), g, atol=1e-12)
        np.testing.assert_allclose(gravity_from_quat(quat_from_gravity(g)), g, atol=1e-12)


def test_bad_field_and_missing_topic_name_the_entry(tmp_path):
    """A wrong field path names the mapping entry and the fields that exist; a missing topic too."""
    p = write_mcap(tmp_path / "log.mcap", _values())
    from rapt.robot_io.mapping import mapping_from_dict

    m = mapping_from_dict(
        {
            "observation": [
                {"names": ["a"], "topic": LOWSTATE_TOPIC, "field": "imu_state.gyro", "index": [0]}
            ]
        },
        source="m.yaml",
    )
    with pytest.raises(DataError, match=r"m.yaml: observation\[0\].*no field 'gyro'.*gyroscope"):
        read_streams(p, m)
    m = mapping_from_dict(
        {"observation": [{"names": ["a"], "topic": "/low_state", "field": "tick"}]}
    )
    with pytest.raises(DataError, match="no messages on topic.*/low_state"):
        read_streams(p, m)
