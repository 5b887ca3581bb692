"""The G1's DDS topics -> the monitor's observation and action, through a robot_io mapping.

The built-in G1 mapping (:func:`rapt.robot_io.unitree.g1_mapping`) names the ROS 2 topics of a
recorded log. On the robot's own bus the same data arrive as::

    /lowstate      <- rt/lowstate   unitree_hg LowState_ (IMU, motor_state[0:29])
    /cmd_vel       <- rt/cmd_vel    geometry_msgs Twist_ (the operator's command; velocity task)
    /policy/action <- rt/lowcmd     unitree_hg LowCmd_: the raw action is recovered from the
                                    position targets, a = (q* - q0) / action_scale

so every mapping entry (fields, index, offset, scale, convert, lag) means here what it means for
a log, and the same code (:func:`rapt.robot_io.extract.vector`) applies it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from rapt.errors import ConfigError
from rapt.robot_io.extract import vector
from rapt.robot_io.mapping import Mapping, Source
from rapt.robot_io.unitree import (
    ACTION_TOPIC,
    CMD_TOPIC,
    G1_DEFAULT_POSE,
    G1_JOINTS,
    LOWSTATE_TOPIC,
    quat_from_gravity,
)

N_JOINTS = 29
DDS_TOPICS = {LOWSTATE_TOPIC: "rt/lowstate", CMD_TOPIC: "rt/cmd_vel", ACTION_TOPIC: "rt/lowcmd"}
"""Mapping topic -> DDS topic that carries it on a G1."""
LOCO_ACTION_SCALE = 0.25
"""Position target = q0 + 0.25 a for the pretrained G1 velocity policies."""


def action_from_targets(q_target: np.ndarray, scale: float | np.ndarray) -> np.ndarray:
    """(29,) joint position targets (rad) of a LowCmd_ -> the policy's raw action, float64."""
    return (np.asarray(q_target[:N_JOINTS], np.float64) - G1_DEFAULT_POSE) / scale


def _compile_path(path: str) -> list[tuple[str, list[int]]]:
    """``motor_state[:].q`` -> [("motor_state", []), ("q", [])]; ``[i]`` kept as indices."""
    plan = []
    for part in path.split("."):
        m = re.fullmatch(r"([A-Za-z_]\w*)((?:\[(?::|\d+)\])*)", part)
        if m is None:
            raise KeyError(f"bad path element {part!r}")
        plan.append((m[1], [int(x) for x in re.findall(r"\[(:|\d+)\]", m[2]) if x != ":"]))
    return plan


def _record_path(rec: np.ndarray, plan: list[tuple[str, list[int]]]) -> np.ndarray:
    """A compiled path on a C-layout record (vectorised: ``[:]`` broadcasts)."""
    arr = rec
    for name, idx in plan:
        if arr.dtype.names is None or name not in arr.dtype.names:
            raise KeyError(f"no field {name!r}; fields here: {list(arr.dtype.names or [])}")
        arr = arr[name]
        for i in idx:
            arr = arr[..., i] if arr.dtype.names else np.take(arr, i, axis=-1)
    return arr.reshape(-1)


@dataclass
class _Bound:
    src: Source
    flat: Source
    """``src`` reading pre-resolved values ``{"_0": ..., "_1": ...}`` (same convert/index/...)."""
    plans: list


def _bind(src: Source) -> _Bound:
    if src.topic not in DDS_TOPICS:
        raise ConfigError(
            f"{src.where}: topic {src.topic} has no DDS counterpart in rapt serve; use "
            f"{', '.join(f'{k} ({v})' for k, v in DDS_TOPICS.items())}"
        )
    if src.joints is not None:
        raise ConfigError(f"{src.where}: 'joints:' (select by name) is not available on the G1 bus")
    plans = [_compile_path(f) for f in src.fields] if src.topic == LOWSTATE_TOPIC else []
    return _Bound(src, replace(src, fields=[f"_{i}" for i in range(len(src.fields))]), plans)


class G1Layout:
    """Builds the checkpoint-ordered (obs, action) of one monitor tick from the latest messages.

    Args:
        mapping: a robot_io mapping over /lowstate, /cmd_vel and /policy/action.
        dim_names, action_names: the checkpoint's order.
        action_scale: LowCmd_ position target = q0 + action_scale * a.
    """

    def __init__(self, mapping: Mapping, dim_names: list[str], action_names: list[str] | None,
                 action_scale: float = LOCO_ACTION_SCALE) -> None:
        mapping.check_layout(dim_names, action_names)
        self.mapping, self.action_scale = mapping, float(action_scale)
        self.obs_sources = [_bind(s) for s in mapping.observation]
        self.act_sources = [_bind(s) for s in mapping.action]
        col = {n: i for i, n in enumerate(dim_names)}
        self._obs_idx = [np.array([col[n] for n in b.src.names]) for b in self.obs_sources]
        acol = {n: i for i, n in enumerate(action_names or [])}
        self._act_idx = [np.array([acol[n] for n in b.src.names]) for b in self.act_sources]
        self.obs = np.zeros(len(dim_names), np.float32)
        self.action = np.zeros(len(action_names or []), np.float32)
        self.needs = {b.src.topic for b in self.obs_sources + self.act_sources}
        self._prev: dict[int, np.ndarray] = {}

    @property
    def needs_command(self) -> bool:
        return CMD_TOPIC in self.needs

    @property
    def needs_lowcmd(self) -> bool:
        return ACTION_TOPIC in self.needs

    def reset(self) -> None:
        """A new segment: lagged entries read 0 until a tick has passed (as in offline scoring)."""
        self._prev.clear()

    def _values(self, b: _Bound, msgs: dict) -> np.ndarray:
        msg = msgs[b.src.topic]
        if b.src.topic == LOWSTATE_TOPIC:
            flat = {f"_{i}": _record_path(msg, p) for i, p in enumerate(b.plans)}
        elif b.src.topic == ACTION_TOPIC:
            a = action_from_targets(msg["motor_cmd"]["q"], self.action_scale)
            flat = {f"_{i}": a for i in range(len(b.src.fields))}
        else:  # a decoded Twist_
            from rapt.robot_io.extract import resolve

            flat = {f"_{i}": resolve(msg, f) for i, f in enumerate(b.src.fields)}
        return vector(b.flat, flat, DDS_TOPICS[b.src.topic])

    def assemble(self, state: np.ndarray, lowcmd: np.ndarray | None, twist) -> tuple[np.ndarray, np.ndarray]:
        """(obs (D,), action (A,)) float32 in the checkpoint's order; arrays are reused."""
        msgs = {LOWSTATE_TOPIC: state, ACTION_TOPIC: lowcmd, CMD_TOPIC: twist}
        current: dict[int, np.ndarray] = {}
        for k, (b, idx) in enumerate(zip(self.obs_sources, self._obs_idx)):
            if b.src.lag:
                if b.src.lag != 1:
                    raise ConfigError(f"{b.src.where}: rapt serve supports lag 0 or 1, not {b.src.lag}")
                current[k] = self._values(b, msgs)
                self.obs[idx] = self._prev.get(k, 0.0)
            else:
                self.obs[idx] = self._values(b, msgs)
        for b, idx in zip(self.act_sources, self._act_idx):
            self.action[idx] = self._values(b, msgs)
        self._prev.update(current)
        return self.obs, self.action


def damping_command(state: np.ndarray | None, kd: float) -> np.ndarray:
    """A sealed LowCmd_ record: zero stiffness, damping ``kd`` (N m s/rad) on joints 0-28.

    This is the usual G1 safe mode: the joints resist motion but hold no pose, so a standing
    robot sinks and falls unless it hangs in a harness.
    """
    from rapt.serve import codec, idl

    cmd = codec.empty(idl.LowCmd_)
    if state is not None:
        cmd["mode_machine"] = state["mode_machine"]
    mc = cmd["motor_cmd"]
    mc["mode"][:N_JOINTS] = 1
    mc["kd"][:N_JOINTS] = kd
    return codec.seal(cmd)


def is_damping(cmd: np.ndarray) -> bool:
    """Whether a LowCmd_ record is a damping command (all stiffness 0, some damping)."""
    mc = cmd["motor_cmd"]
    return bool(np.all(mc["kp"][:N_JOINTS] == 0) and np.any(mc["kd"][:N_JOINTS] > 0))


def lowstate_from_obs(obs: np.ndarray, col: dict[str, int], tick_ms: int) -> np.ndarray:
    """A sealed LowState_ record from a monitor observation in the simulator's layout.

    The IMU quaternion carries the observation's tilt with zero yaw (``proj_grav_*`` is all the
    monitor and the velocity policies use); ``col`` maps dimension names to columns of ``obs``.
    """
    from rapt.serve import codec, idl

    rec = codec.empty(idl.LowState_)
    rec["tick"] = tick_ms
    imu = rec["imu_state"]
    g = np.array([obs[col[f"proj_grav_{a}"]] for a in "xyz"], np.float64)
    imu["quaternion"] = quat_from_gravity(g)
    imu["gyroscope"] = [obs[col[f"base_ang_vel_{a}"]] for a in "xyz"]
    ms = rec["motor_state"]
    ms["mode"][:N_JOINTS] = 1
    ms["q"][:N_JOINTS] = np.array([obs[col[f"q_{j}"]] for j in G1_JOINTS], np.float64) + G1_DEFAULT_POSE
    ms["dq"][:N_JOINTS] = [obs[col[f"dq_{j}"]] for j in G1_JOINTS]
    return codec.seal(rec)


def lowcmd_from_targets(q_target: np.ndarray, kp: np.ndarray, kd: np.ndarray, mode_machine: int = 0) -> np.ndarray:
    """A sealed LowCmd_ record: position targets with PD gains on joints 0-28."""
    from rapt.serve import codec, idl

    cmd = codec.empty(idl.LowCmd_)
    cmd["mode_machine"] = mode_machine
    mc = cmd["motor_cmd"]
    mc["mode"][:N_JOINTS] = 1
    mc["q"][:N_JOINTS] = q_target
    mc["kp"][:N_JOINTS] = kp
    mc["kd"][:N_JOINTS] = kd
    return codec.seal(cmd)


def twist_from_command(cmd: np.ndarray):
    from rapt.serve import idl

    return idl.Twist_(idl.Vector3_(float(cmd[0]), float(cmd[1]), 0.0), idl.Vector3_(0.0, 0.0, float(cmd[2])))
