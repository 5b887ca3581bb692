"""What the robot's sensors report, and the named monitor observation built from it.

Monitor observation layout (physical units, names in order)::

    base_ang_vel_{x,y,z}      3   gyro, pelvis frame (rad/s)
    proj_grav_{x,y,z}         3   gravity direction in the pelvis frame (unit vector)
    cmd_{vx,vy,yaw}           3   velocity command (m/s, m/s, rad/s)   -- velocity task only
    q_<joint>                29   joint position minus the default pose (rad)
    dq_<joint>               29   joint velocity (rad/s)
    act_<joint>              29   previous raw policy output (the "last action")

``<joint>`` is the MJCF joint name without ``_joint``, e.g. ``q_left_hip_pitch``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rapt.robots.g1 import JOINT_BODY_PARTS
from rapt.sim._math import projected_gravity
from rapt.sim.scene import DEFAULT_POSE, G1, JOINTS

AXES = ("x", "y", "z")
COMMAND_NAMES = ("cmd_vx", "cmd_vy", "cmd_yaw")
BASE_STATE_NAMES = (
    "pos_x", "pos_y", "pos_z", "quat_w", "quat_x", "quat_y", "quat_z",
    "lin_vel_x", "lin_vel_y", "lin_vel_z", "ang_vel_x", "ang_vel_y", "ang_vel_z",
)  # fmt: skip
"""base_state: pelvis world position, orientation (wxyz), world linear velocity, body angular
velocity; the ground truth, never corrupted."""


@dataclass
class Reading:
    """One sample of the proprioceptive sensors.

    quat: (4,) IMU orientation wxyz; gyro: (3,) rad/s body frame; q, dq: (29,) joint position
    (absolute, rad) and velocity (rad/s) in policy order.
    """

    quat: np.ndarray
    gyro: np.ndarray
    q: np.ndarray
    dq: np.ndarray

    @property
    def gravity(self) -> np.ndarray:
        return projected_gravity(self.quat)

    def copy(self) -> Reading:
        return Reading(self.quat.copy(), self.gyro.copy(), self.q.copy(), self.dq.copy())


def read_true(g1: G1, data) -> Reading:
    """The exact state, as a perfect sensor would report it."""
    return Reading(
        quat=data.qpos[3:7].copy(),
        gyro=data.qvel[3:6].copy(),
        q=data.qpos[g1.qpos_adr].copy(),
        dq=data.qvel[g1.dof_adr].copy(),
    )


def base_state(data) -> np.ndarray:
    """(13,) ground-truth pelvis state, see :data:`BASE_STATE_NAMES`."""
    return np.concatenate([data.qpos[0:7], data.qvel[0:6]])


def monitor_names(task: str) -> list[str]:
    """The D names of the monitor observation for ``task``."""
    names = [f"base_ang_vel_{a}" for a in AXES] + [f"proj_grav_{a}" for a in AXES]
    if task == "velocity":
        names += list(COMMAND_NAMES)
    for prefix in ("q", "dq", "act"):
        names += [f"{prefix}_{j}" for j in JOINTS]
    return names


def action_names() -> list[str]:
    return [f"act_{j}" for j in JOINTS]


def monitor_obs(r: Reading, command: np.ndarray | None, last_action: np.ndarray) -> np.ndarray:
    """The named observation vector (float32) for one step."""
    parts = [r.gyro, r.gravity]
    if command is not None:
        parts.append(command)
    parts += [r.q - DEFAULT_POSE, r.dq, last_action]
    return np.concatenate(parts).astype(np.float32)


_COMMAND_RANGE = (-1.0, 1.0)
"""The loco policies' ``command_ranges`` metadata: vx, vy and yaw rate all in [-1, 1]."""


def channel_schema(task: str, g1: G1 | None = None, gyro_range: float | None = None):
    """The declared :class:`rapt.channels.ChannelSchema` of the monitor observation for ``task``.

    Every channel declares its envelope:

    * joint positions: the simulated MJCF's joint ranges, relative to the default pose like the
      observation;
    * joint velocities: the URDF's velocity limits (``g1_29dof.urdf``, 20-37 rad/s);
    * the gyro: the IMU's full-scale range (``gyro_range``, default
      :data:`rapt.envelopes.TYPICAL_GYRO_RANGE`, +-2000 deg/s);
    * projected gravity within [-1, 1] (a unit vector);
    * the command within the policies' declared command ranges;
    * the last action within the policies' clip of their raw output (+-100).
    """
    from rapt.channels import ChannelSchema, ChannelSpec
    from rapt.envelopes import TYPICAL_GYRO_RANGE, apply_limits, limits_from_mjmodel, read_urdf
    from rapt.sim.assets import robot_urdf
    from rapt.sim.policies import ACTION_CLIP
    from rapt.sim.scene import build_g1

    g1 = g1 or build_g1()
    specs = [ChannelSpec(f"base_ang_vel_{a}", "gyro", axis=a, group="imu", unit="rad/s")
             for a in AXES]  # fmt: skip
    specs += [ChannelSpec(f"proj_grav_{a}", "gravity", axis=a, group="imu", lo=-1.0, hi=1.0)
              for a in AXES]  # fmt: skip
    if task == "velocity":
        specs += [ChannelSpec(n, "command", axis=n.removeprefix("cmd_"), group="command",
                              lo=_COMMAND_RANGE[0], hi=_COMMAND_RANGE[1],
                              unit="rad/s" if n == "cmd_yaw" else "m/s")
                  for n in COMMAND_NAMES]  # fmt: skip
    specs += [ChannelSpec(f"q_{j}", "joint_pos", joint=j, group=JOINT_BODY_PARTS[j], unit="rad")
              for j in JOINTS]  # fmt: skip
    specs += [ChannelSpec(f"dq_{j}", "joint_vel", joint=j, group=JOINT_BODY_PARTS[j], unit="rad/s")
              for j in JOINTS]  # fmt: skip
    specs += [ChannelSpec(f"act_{j}", "last_action", joint=j, group=JOINT_BODY_PARTS[j])
              for j in JOINTS]  # fmt: skip
    schema = ChannelSchema(tuple(specs), source=f"sim:g1:{task}")
    # the simulated model's position ranges first (the mjlab model's differ), the URDF's
    # velocity (and effort) limits for what the MJCF does not declare
    limits = limits_from_mjmodel(g1.model, "MJCF").merged(read_urdf(robot_urdf()))
    got = apply_limits(schema, limits, offsets=dict(zip(JOINTS, DEFAULT_POSE.tolist())),
                       gyro_range=TYPICAL_GYRO_RANGE if gyro_range is None else gyro_range,
                       action_clip=ACTION_CLIP)  # fmt: skip
    schema = replace(got.schema, notes=())
    schema.check_names(monitor_names(task), where=f"G1 {task} observation")
    return schema
