"""The pretrained ONNX policies and the exact observations they were trained on.

Both observation layouts concatenate terms in alphabetical order of their names (see
``docs/sim.md``). A policy sees a :class:`~rapt.sim.sensors.Reading`, which may be corrupted by an
observation fault: the closed loop reacts to what the sensors say, not to the truth.
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np

from rapt._deps import require
from rapt.sim._math import (
    quat_conj,
    quat_from_axis_angle,
    quat_mul,
    quat_to_mat,
    xyzw_to_wxyz,
    yaw_of,
)
from rapt.sim.assets import policy_file
from rapt.sim.scene import DEFAULT_POSE, G1, JOINTS
from rapt.sim.sensors import Reading

ACTION_CLIP = 100.0
GAIT_DT = 2 * np.pi / 50  # 1 Hz gait phase at 50 Hz


def _session(path):
    ort = require("onnxruntime", extra="sim", purpose="running the pretrained policies")
    opts = ort.SessionOptions()
    # One thread per process: collection parallelises over processes instead.
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


class Policy:
    """Common part: ONNX session, PD gains from its metadata, action scale.

    Attributes:
        kp, kd: (29,) PD gains in policy order. scale: (29,) action scale (rad per unit).
    """

    task = ""
    obs_dim = 0

    def __init__(self, name: str):
        self.name = name
        self.session = _session(policy_file(self.task, name))
        meta = self.session.get_modelmeta().custom_metadata_map
        names = [n.removesuffix("_joint") for n in json.loads(meta["dof_names"])]
        order = [names.index(j) for j in JOINTS]  # map by name, never by position
        self.kp = np.asarray(json.loads(meta["kp"]), float)[order]
        self.kd = np.asarray(json.loads(meta["kd"]), float)[order]
        self._in = self.session.get_inputs()[0].name

    def target(self, action: np.ndarray) -> np.ndarray:
        """Joint position targets q* (29,) for a raw action."""
        return DEFAULT_POSE + self.scale * np.clip(action, -ACTION_CLIP, ACTION_CLIP)


class LocoPolicy(Policy):
    """Velocity tracking (100-dim ``actor_obs``); the command is set by the task each step."""

    task = "velocity"
    obs_dim = 100

    def __init__(self, name: str):
        super().__init__(name)
        self.scale = np.full(29, 0.25)
        self.reset()

    def reset(self) -> None:
        self.phase = np.array([0.0, np.pi])
        self.command = np.zeros(3)  # vx, vy, yaw rate

    def observe(self, r: Reading, last_action: np.ndarray) -> np.ndarray:
        """Advance the gait phase and build the policy input (1, 100)."""
        cmd = self.command
        if np.linalg.norm(cmd[:2]) < 0.01 and abs(cmd[2]) < 0.01:
            self.phase = np.array([np.pi, np.pi])  # standing still
        else:
            if np.all(self.phase == np.pi):
                self.phase = np.array([0.0, np.pi])  # a command came back: restart the gait
            self.phase = (self.phase + GAIT_DT + np.pi) % (2 * np.pi) - np.pi
        obs = np.concatenate([
            last_action, 0.25 * r.gyro, cmd[2:3], cmd[0:2], np.cos(self.phase),
            r.q - DEFAULT_POSE, 0.05 * r.dq, r.gravity, np.sin(self.phase),
        ])  # fmt: skip
        return obs.astype(np.float32)[None]

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = self.session.run(None, {self._in: obs})[0][0]
        return np.clip(out.astype(float), -ACTION_CLIP, ACTION_CLIP)


@lru_cache(maxsize=4)
def _reference(name: str):
    """Tabulate the motion embedded in the dance ONNX: (F, 29) pos, vel, (F, 3), (F, 4) wxyz."""
    session = _session(policy_file("dance", name))
    zero = np.zeros((1, 154), np.float32)
    rows = []
    end = session.run(None, {"obs": zero, "time_step": np.array([[1e7]], np.float32)})[1:]
    for k in range(20000):
        out = session.run(None, {"obs": zero, "time_step": np.array([[k]], np.float32)})[1:]
        rows.append([o[0] for o in out])
        if k > 100 and all(np.array_equal(a, b) for a, b in zip(out, end, strict=True)):
            break  # clipped: past the last frame
    pos, vel, xyz, quat = (np.array(c, float) for c in zip(*rows, strict=True))
    return pos, vel, xyz, np.array([xyzw_to_wxyz(q) for q in quat])


class DancePolicy(Policy):
    """Whole-body motion tracking (154-dim ``obs`` + ``time_step``), reference inside the ONNX."""

    task = "dance"
    obs_dim = 154

    def __init__(self, name: str, g1: G1):
        super().__init__(name)
        mujoco = require("mujoco", extra="sim")
        self.mujoco = mujoco
        # PPO was trained with scale 0.25·effort/kp; FastSAC with 1.0 (per-joint scale fells it).
        self.scale = 0.25 * g1.effort / self.kp if name == "ppo" else np.ones(29)
        self.ref_q, self.ref_dq, self.ref_xyz, self.ref_quat = _reference(name)
        self.n_frames = len(self.ref_q)
        self._g1 = g1
        self._kin = mujoco.MjData(g1.model)  # forward kinematics of the *measured* state
        self.reset(0)

    def reset(self, start_frame: int) -> None:
        self.start = int(start_frame)
        self.frame = self.start
        # Remove the motion's heading at the start: the robot starts facing +x.
        yaw = yaw_of(self.ref_quat[self.start])
        self.yaw_fix = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), -yaw)

    def ref_torso_quat(self, frame: int) -> np.ndarray:
        return quat_mul(self.yaw_fix, self.ref_quat[min(frame, self.n_frames - 1)])

    def torso_quat(self, r: Reading) -> np.ndarray:
        """World orientation of ``torso_link`` from the measured IMU quaternion and joints."""
        kin = self._kin
        kin.qpos[:] = 0.0
        kin.qpos[3:7] = r.quat
        kin.qpos[self._g1.qpos_adr] = r.q
        self.mujoco.mj_kinematics(self._g1.model, kin)
        return kin.xquat[self._g1.torso].copy()

    def observe(self, r: Reading, last_action: np.ndarray) -> np.ndarray:
        """Build the policy input (1, 154) for the current frame."""
        k = min(self.frame, self.n_frames - 1)
        rel = quat_mul(quat_conj(self.torso_quat(r)), self.ref_torso_quat(k))
        ori = quat_to_mat(rel)[:, :2].reshape(-1)
        obs = np.concatenate([
            last_action, r.gyro, r.q - DEFAULT_POSE, r.dq, self.ref_q[k], self.ref_dq[k], ori,
        ])  # fmt: skip
        return obs.astype(np.float32)[None]

    def act(self, obs: np.ndarray) -> np.ndarray:
        ts = np.array([[min(self.frame, self.n_frames - 1)]], np.float32)
        out = self.session.run(["actions"], {"obs": obs, "time_step": ts})[0][0]
        self.frame += 1
        return np.clip(out.astype(float), -ACTION_CLIP, ACTION_CLIP)


def load_policy(task: str, name: str, g1: G1) -> Policy:
    """The policy for ``task`` (velocity|dance) and ``name`` (ppo|fastsac)."""
    policy_file(task, name)  # validates both names with a clear error
    return LocoPolicy(name) if task == "velocity" else DancePolicy(name, g1)
