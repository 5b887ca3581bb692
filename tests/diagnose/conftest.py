"""A constructed walking log for the diagnosis tests: physics holds until a test breaks it.

Joint positions integrate their velocities, the gravity direction turns with the gyro, each joint
follows its action target three steps later; sensors carry uniform noise.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from rapt.channels import ChannelSchema

DT, T, ONSET = 0.02, 700, 400
JOINTS = [
    "left_hip_pitch",
    "left_knee",
    "left_elbow",
    "right_hip_pitch",
    "right_knee",
    "right_elbow",
    "waist_yaw",
]


def _rotation(w: np.ndarray) -> np.ndarray:
    """exp([w]x) by Rodrigues."""
    a = np.linalg.norm(w)
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _walk(seed: int = 0):
    """(obs, names, actions, action_names) of a consistent, noisy 14 s walk at 50 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(T + 3) * DT
    q, dq = [], []
    for j, name in enumerate(JOINTS):
        phase = 0.0 if name.startswith("left") else np.pi
        amp = 0.02 if "elbow" in name or "waist" in name else 0.3 + 0.05 * j
        f1, f2 = 1.1, 2.3
        q.append(amp * np.sin(2 * np.pi * f1 * t + phase) + 0.3 * amp * np.sin(2 * np.pi * f2 * t))
        dq.append(
            amp
            * 2
            * np.pi
            * (f1 * np.cos(2 * np.pi * f1 * t + phase) + 0.3 * f2 * np.cos(2 * np.pi * f2 * t))
        )
    q, dq = np.array(q).T, np.array(dq).T
    actions = q[3:] / 0.2  # the joint reaches 0.2 x its target three steps later
    q, dq = q[:T], dq[:T]
    w = np.stack(
        [
            0.4 * np.sin(2 * np.pi * 1.1 * t[:T] + 0.3),
            0.3 * np.sin(2 * np.pi * 2.2 * t[:T]),
            0.1 * np.sin(2 * np.pi * 0.5 * t[:T]),
        ],
        1,
    )
    R, grav = np.eye(3), []
    for k in range(T):
        grav.append(R.T @ np.array([0.0, 0.0, -1.0]))
        R = R @ _rotation(w[k] * DT)
    gyro = w + rng.uniform(-0.05, 0.05, w.shape)
    cols = {"base_ang_vel_" + c: gyro[:, i] for i, c in enumerate("xyz")}
    cols |= {"proj_grav_" + c: np.array(grav)[:, i] for i, c in enumerate("xyz")}
    cols |= {"cmd_vx": np.full(T, 0.5)}
    cols |= {"q_" + n: q[:, j] + rng.uniform(-0.01, 0.01, T) for j, n in enumerate(JOINTS)}
    cols |= {"dq_" + n: dq[:, j] + rng.uniform(-0.1, 0.1, T) for j, n in enumerate(JOINTS)}
    prev = np.vstack([np.zeros((1, len(JOINTS))), actions[:-1]])
    cols |= {"act_" + n: prev[:, j] for j, n in enumerate(JOINTS)}
    names = list(cols)
    return np.stack([cols[n] for n in names], 1), names, actions, ["act_" + n for n in JOINTS]


def _schema(names: list[str]) -> ChannelSchema:
    """The roles of the constructed log, declared the way a user's role map would."""
    roles = {"q_": "joint_pos", "dq_": "joint_vel", "act_": "last_action"}
    rmap: dict[str, dict] = {}
    for n in names:
        for prefix, role in roles.items():
            if n.startswith(prefix):
                rmap[n] = {"role": role, "joint": n[len(prefix) :]}
        if n.startswith("base_ang_vel_"):
            rmap[n] = {"role": "gyro", "axis": n[-1]}
        elif n.startswith("proj_grav_"):
            rmap[n] = {"role": "gravity", "axis": n[-1]}
        elif n.startswith("cmd_"):
            rmap[n] = {"role": "command", "axis": n[4:]}
    return ChannelSchema.from_role_map(names, rmap, source="test role map")



@pytest.fixture(scope="session")
def walklog() -> SimpleNamespace:
    """``walk(seed)`` -> (obs, names, actions, action_names); ``schema(names)``; DT, T, ONSET."""
    return SimpleNamespace(walk=_walk, schema=_schema, DT=DT, T=T, ONSET=ONSET, JOINTS=JOINTS)
