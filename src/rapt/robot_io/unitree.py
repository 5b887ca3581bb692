"""Unitree G1 (29 DoF) low-level state: the built-in mapping and an episode -> MCAP exporter.

``unitree_hg/msg/LowState`` carries 35 motor slots; the 29-DoF G1 fills slots 0-28 in the order
of :data:`G1_JOINTS` (legs, waist, arms), the rest are unused. The IMU quaternion is (w, x, y, z).
The built-in mapping produces the simulator's monitor observation (see docs/sim.md): gyro,
projected gravity, the velocity command (``/cmd_vel``, geometry_msgs/Twist), joint positions
relative to the default pose, joint velocities, and the policy's last action (``/policy/action``,
std_msgs/Float32MultiArray, one monitor step earlier); the action is the same topic.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rapt._deps import require
from rapt.data.episodes import Episodes
from rapt.envelopes import TYPICAL_GYRO_RANGE
from rapt.errors import DataError
from rapt.robot_io import mapping as _mapping
from rapt.robot_io.mapping import Mapping, mapping_from_dict
from rapt.robot_io.messages import encoder, schema_text, short_name
from rapt.robots.g1 import JOINT_BODY_PARTS, installed_urdf
from rapt.robots.g1 import JOINTS as G1_JOINTS  # noqa: F401 (re-exported)

"""LowState motor slots 0-28 of the 29-DoF G1."""
N_MOTOR_SLOTS = 35

_LEG = [-0.312, 0.0, 0.0, 0.669, -0.363, 0.0]
G1_DEFAULT_POSE = np.array(
    _LEG
    + _LEG
    + [0.0] * 3
    + [0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
    + [0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]
)
"""The default pose (rad) the simulator's policies use; ``q_<joint>`` is q minus this."""
_mapping._NAMED_OFFSETS["g1_default_pose"] = G1_DEFAULT_POSE

LOWSTATE_TOPIC, CMD_TOPIC, ACTION_TOPIC = "/lowstate", "/cmd_vel", "/policy/action"


def g1_mapping_dict(command: bool = True) -> dict:
    """The built-in G1 mapping as the YAML structure (write it out to start your own)."""
    obs = [
        {
            "names": "base_ang_vel_{axis}",
            "topic": LOWSTATE_TOPIC,
            "field": "imu_state.gyroscope",
            "kind": "gyro",
            "group": "imu",
        },
        {
            "names": "proj_grav_{axis}",
            "topic": LOWSTATE_TOPIC,
            "field": "imu_state.quaternion",
            "convert": "gravity_from_quat_wxyz",
            "group": "imu",
            "envelope": [-1.0, 1.0],  # a unit vector
        },
    ]
    if command:
        obs.append(
            {
                "names": ["cmd_vx", "cmd_vy", "cmd_yaw"],
                "topic": CMD_TOPIC,
                "fields": ["linear.x", "linear.y", "angular.z"],
                "kind": "command",
                "group": "command",
            }
        )
    groups = [JOINT_BODY_PARTS[j] for j in G1_JOINTS]
    obs += [
        {
            "names": "q_{joint}",
            "topic": LOWSTATE_TOPIC,
            "field": "motor_state[:].q",
            "index": "0-28",
            "offset": "g1_default_pose",
            "kind": "joint_position",
            "group": groups,
        },
        {
            "names": "dq_{joint}",
            "topic": LOWSTATE_TOPIC,
            "field": "motor_state[:].dq",
            "index": "0-28",
            "kind": "joint_velocity",
            "group": groups,
        },
        {
            "names": "act_{joint}",
            "topic": ACTION_TOPIC,
            "field": "data",
            "lag": 1,
            "kind": "last_action",
            "group": groups,
        },
    ]
    out = {
        "rate_hz": 50,
        "joints": list(G1_JOINTS),
        # the IMU's full-scale range and, where the G1 description is installed, its URDF's joint
        # limits: the same declared envelope as the simulator's schema (the last action's clip
        # belongs to the policy, so it is left to the user's mapping)
        "gyro_range": TYPICAL_GYRO_RANGE,
        "observation": obs,
        "action": [{"names": "act_{joint}", "topic": ACTION_TOPIC, "field": "data"}],
    }
    urdf = installed_urdf()
    if urdf is not None:
        out["urdf"] = str(urdf)
    return out




def g1_mapping(command: bool = True) -> Mapping:
    """The built-in mapping for the G1 LowState (``command=False`` for the dance task)."""
    return mapping_from_dict(g1_mapping_dict(command), source="built-in g1 mapping")


def quat_from_gravity(g: np.ndarray) -> np.ndarray:
    """A unit quaternion (w, x, y, z) whose projected gravity is ``g`` (yaw is arbitrary: 0)."""
    g = np.asarray(g, np.float64) / np.linalg.norm(g)
    down = np.array([0.0, 0.0, -1.0])
    c = float(np.dot(g, down))
    axis = np.cross(g, down)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.array([1.0, 0, 0, 0]) if c > 0 else np.array([0.0, 1.0, 0, 0])
    half = 0.5 * np.arctan2(s, c)
    return np.concatenate([[np.cos(half)], np.sin(half) * axis / s])


def export_lowstate_mcap(
    episodes: Episodes,
    out: str | os.PathLike,
    gap_s: float = 1.0,
    start_ns: int = 1_700_000_000 * 10**9,
) -> Path:
    """Write G1 episodes as a LowState-like MCAP (``/lowstate``, ``/cmd_vel``, ``/policy/action``).

    Episodes follow each other with ``gap_s`` of silence, so reading the file back with the
    built-in mapping gives one segment (and one monitor reset) per episode.
    """
    writer_mod = require("mcap.writer", extra="robot", purpose="writing MCAP files")
    names = episodes.dim_names
    need = [f"{p}_{j}" for p in ("q", "dq") for j in G1_JOINTS] + ["base_ang_vel_x", "proj_grav_x"]
    missing = [n for n in need if n not in names]
    if missing:
        raise DataError(
            f"{episodes.source}: not a G1 episode set (missing {missing[:4]}); export "
            "needs the simulator's layout (rapt sim collect)"
        )
    if episodes.actions is None:
        raise DataError(
            f"{episodes.source}: episodes have no actions; the export writes them to {ACTION_TOPIC}"
        )
    col = {n: i for i, n in enumerate(names)}
    iq = [col[f"q_{j}"] for j in G1_JOINTS]
    idq = [col[f"dq_{j}"] for j in G1_JOINTS]
    igy = [col[f"base_ang_vel_{a}"] for a in "xyz"]
    igr = [col[f"proj_grav_{a}"] for a in "xyz"]
    icmd = [col[c] for c in ("cmd_vx", "cmd_vy", "cmd_yaw")] if "cmd_vx" in col else None
    dt_ns = int(round(episodes.dt * 1e9))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    types = {
        LOWSTATE_TOPIC: "unitree_hg/msg/LowState",
        ACTION_TOPIC: "std_msgs/msg/Float32MultiArray",
    }
    if icmd:
        types[CMD_TOPIC] = "geometry_msgs/msg/Twist"
    with open(out, "wb") as f:
        w = writer_mod.Writer(f)
        w.start(profile="ros2", library="rapt-monitor")
        enc, chan = {}, {}
        for topic, full in types.items():
            sid = w.register_schema(short_name(full), "ros2msg", schema_text(full).encode())
            chan[topic] = w.register_channel(topic, "cdr", sid)
            enc[topic] = encoder(full)
        t_ns = start_ns
        idle = [{"q": 0.0, "dq": 0.0} for _ in range(N_MOTOR_SLOTS - len(G1_JOINTS))]
        for e in range(len(episodes)):
            obs, act = episodes.obs[e].astype(np.float64), episodes.actions[e]
            for t in range(obs.shape[0]):
                o = obs[t]
                q = o[iq] + G1_DEFAULT_POSE
                motors = [{"mode": 1, "q": float(q[k]), "dq": float(o[idq[k]])} for k in range(29)]
                msg = {
                    "tick": (t_ns // 1_000_000) & 0xFFFFFFFF,
                    "imu_state": {
                        "quaternion": quat_from_gravity(o[igr]).tolist(),
                        "gyroscope": o[igy].tolist(),
                    },
                    "motor_state": motors + idle,
                }
                w.add_message(
                    chan[LOWSTATE_TOPIC],
                    log_time=t_ns,
                    publish_time=t_ns,
                    sequence=t,
                    data=enc[LOWSTATE_TOPIC](msg),
                )
                if icmd:
                    c = o[icmd]
                    tw = {
                        "linear": {"x": c[0], "y": c[1], "z": 0.0},
                        "angular": {"x": 0.0, "y": 0.0, "z": c[2]},
                    }
                    w.add_message(
                        chan[CMD_TOPIC],
                        log_time=t_ns,
                        publish_time=t_ns,
                        sequence=t,
                        data=enc[CMD_TOPIC](tw),
                    )
                w.add_message(
                    chan[ACTION_TOPIC],
                    log_time=t_ns,
                    publish_time=t_ns,
                    sequence=t,
                    data=enc[ACTION_TOPIC]({"data": act[t].tolist()}),
                )
                t_ns += dt_ns
            t_ns += int(gap_s * 1e9)
        w.finish()
    return out
