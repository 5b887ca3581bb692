"""A picture of the simulated robot at the detection step, rebuilt from what the episode recorded.

Simulator episodes carry the ground-truth pelvis state (``extras["base_state"]``: position,
quaternion wxyz, velocities) and the uncorrupted monitor observation (``extras["obs_clean"]``,
whose ``q_<joint>`` columns are joint angles minus the default pose). Those two give the full
MuJoCo ``qpos``::

    qpos = [ pos_xyz (3) | quat_wxyz (4) | joint angles at the MJCF addresses (29) ]
                 base_state[0:7]            DEFAULT_POSE + q_<joint>

MuJoCo and :mod:`rapt.sim` are imported only when a frame is drawn, so the monitor core still
runs without them; every failure becomes a note, never an error of ``rapt explain``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def recorded_qpos(base_state: np.ndarray, obs_clean: np.ndarray, dim_names: list[str],
                  joints: list[str], default_pose: np.ndarray, qpos_adr: np.ndarray,
                  nq: int) -> np.ndarray:
    """The (nq,) qpos of one step.

    Args:
        base_state: (13,) pelvis state of that step (only the first 7 are used).
        obs_clean: (D,) true monitor observation of that step, columns named by ``dim_names``.
        joints: the policy-order joint names (``rapt.robots.g1.JOINTS``).
        default_pose: (len(joints),) rad; qpos_adr: (len(joints),) qpos address of each joint.
    """
    col = {n: k for k, n in enumerate(dim_names)}
    missing = [j for j in joints if f"q_{j}" not in col]
    if missing:
        raise KeyError(f"obs_clean lacks joint positions q_{missing[0]} (and {len(missing) - 1} more)")
    qpos = np.zeros(nq)
    pose = np.asarray(base_state[:7], np.float64)
    pose[3:7] /= np.linalg.norm(pose[3:7]) or 1.0  # recorded as float32
    qpos[:7] = pose
    q_rel = np.array([obs_clean[col[f"q_{j}"]] for j in joints], np.float64)
    qpos[np.asarray(qpos_adr)] = np.asarray(default_pose) + q_rel
    return qpos


def render_keyframe(ep, dim_names: list[str], step: int, path: Path, width: int = 480,
                    height: int = 360) -> tuple[Path | None, str]:
    """Render ``ep`` at ``step`` to ``path``; returns (path or None, a one-line note)."""
    if "base_state" not in ep.extras or "obs_clean" not in ep.extras:
        return None, "no keyframe: not a simulator episode (no base_state / obs_clean recorded)"
    try:
        from rapt.sim import render  # sets MUJOCO_GL=osmesa unless the caller chose a backend
        from rapt.sim.scene import DEFAULT_POSE, JOINTS
    except ImportError as exc:
        return None, f"no keyframe: the simulator stack is not installed ({exc})"
    try:
        camera = render._Camera(width, height)
    except Exception as exc:  # no GL backend, missing meshes: keep the rest of the package
        return None, f"no keyframe: rendering unavailable ({str(exc).splitlines()[0][:200]})"
    try:
        m, mj = camera.model, camera.mujoco
        adr = [m.jnt_qposadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, f"{j}_joint")] for j in JOINTS]
        qpos = recorded_qpos(ep.extras["base_state"][step], ep.extras["obs_clean"][step],
                             list(dim_names), list(JOINTS), DEFAULT_POSE, np.array(adr), m.nq)
        render.write_png(path, camera.frame(qpos))
    except Exception as exc:
        return None, f"no keyframe: {type(exc).__name__}: {str(exc)[:200]}"
    finally:
        camera.close()
    return path, f"robot at the detection step {step}, rebuilt from the recorded base state"
