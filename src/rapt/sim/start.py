"""Initial states: the default pose for walking, a random frame of the reference for dancing."""

from __future__ import annotations

import numpy as np

from rapt.sim._math import quat_conj, quat_mul
from rapt.sim.scene import DEFAULT_POSE, G1, lowest_point

CLEARANCE = 0.002
"""The lowest collision geom starts this far (m) above the floor."""


def initial_state(g1: G1, policy, rng: np.random.Generator, n_steps: int):
    """(qpos, qvel, start_frame) for a new episode; always the same number of draws from ``rng``."""
    m = g1.model
    qpos, qvel = m.qpos0.copy(), np.zeros(m.nv)
    qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    noise = rng.normal(0.0, 0.02, 29)
    frame = 0
    if policy.task == "velocity":
        qpos[g1.qpos_adr] = DEFAULT_POSE + 0.5 * noise
    else:
        last = max(policy.n_frames - n_steps - 1, 1)
        frame = int(rng.integers(0, last))
        policy.reset(frame)
        qpos[g1.qpos_adr] = policy.ref_q[frame] + noise
        qvel[g1.dof_adr] = policy.ref_dq[frame]
        qpos[3:7] = _pelvis_for_torso(g1, qpos, policy.ref_torso_quat(frame))
    return qpos, qvel, frame


def _pelvis_for_torso(g1: G1, qpos: np.ndarray, torso_world: np.ndarray) -> np.ndarray:
    """Pelvis orientation that puts the torso at ``torso_world`` given the joint angles."""
    import mujoco

    d = mujoco.MjData(g1.model)
    d.qpos[:] = qpos
    d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    mujoco.mj_kinematics(g1.model, d)
    torso_in_pelvis = d.xquat[g1.torso]
    q = quat_mul(torso_world, quat_conj(torso_in_pelvis))
    return q / np.linalg.norm(q)


def place_on_floor(g1: G1, model, data) -> None:
    """Shift the base vertically so the lowest collision geom is :data:`CLEARANCE` above z = 0."""
    import mujoco

    data.qpos[2] = 1.0
    mujoco.mj_kinematics(model, data)
    data.qpos[2] += CLEARANCE - lowest_point(g1, data)
    mujoco.mj_forward(model, data)
