"""A picture of the simulated robot at the detection step, rebuilt from what the episode recorded.

Simulator episodes carry the ground-truth pelvis state (``extras["base_state"]``: position,
quaternion wxyz, velocities) and the uncorrupted monitor observation (``extras["obs_clean"]``,
whose ``q_<joint>`` columns are joint angles minus the default pose). Those two give the full
MuJoCo ``qpos``::

    qpos = [ pos_xyz (3) | quat_wxyz (4) | joint angles at the MJCF addresses (29) ]
                 base_state[0:7]            DEFAULT_POSE + q_<joint>

Drawing the robot is a :class:`KeyframeRenderer`'s job, which the simulator provides
(:class:`rapt.sim.render.G1Keyframe`) and the caller hands over: ``rapt explain`` installs it
with :func:`use_renderer`, or a caller passes ``renderer=``. This package never imports the
simulator or MuJoCo, and every failure becomes a note, never an error of ``rapt explain``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np


class RenderingUnavailable(RuntimeError):
    """The renderer is installed but cannot draw here (no GL backend, missing meshes)."""


class KeyframeRenderer(Protocol):
    """Draws the robot of a simulator episode at one step."""

    def __call__(self, ep, dim_names: list[str], step: int, path: Path, width: int,
                 height: int) -> None:  # fmt: skip
        """Write a ``width`` x ``height`` PNG of ``ep`` at ``step`` to ``path``.

        Raises ImportError when its stack is not installed and :class:`RenderingUnavailable` when
        it cannot draw on this machine; any other error is reported as it is.
        """


_renderer: KeyframeRenderer | None = None


def use_renderer(renderer: KeyframeRenderer | None) -> KeyframeRenderer | None:
    """Draw every later keyframe with ``renderer`` (None: no keyframes); returns the previous one."""
    global _renderer
    previous, _renderer = _renderer, renderer
    return previous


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
                    height: int = 360,
                    renderer: KeyframeRenderer | None = None) -> tuple[Path | None, str]:  # fmt: skip
    """Render ``ep`` at ``step`` to ``path``; returns (path or None, a one-line note).

    ``renderer``: what draws the robot; default the one installed with :func:`use_renderer`.
    """
    if "base_state" not in ep.extras or "obs_clean" not in ep.extras:
        return None, "no keyframe: not a simulator episode (no base_state / obs_clean recorded)"
    renderer = renderer if renderer is not None else _renderer
    if renderer is None:
        return None, ("no keyframe: no renderer installed ('rapt explain' draws the robot with "
                      "the simulator: pip install 'rapt-monitor[sim]')")  # fmt: skip
    try:
        renderer(ep, list(dim_names), step, Path(path), width, height)
    except ImportError as exc:
        return None, f"no keyframe: the simulator stack is not installed ({exc})"
    except RenderingUnavailable as exc:
        return None, f"no keyframe: rendering unavailable ({str(exc).splitlines()[0][:200]})"
    except Exception as exc:  # noqa: BLE001 - a keyframe never fails the evidence package
        return None, f"no keyframe: {type(exc).__name__}: {str(exc)[:200]}"
    return Path(path), f"robot at the detection step {step}, rebuilt from the recorded base state"
