"""Body-part grouping and signal kinds from dimension names alone.

G1 names (``q_left_knee``, ``dq_waist_yaw``, ``act_right_elbow``, ``base_ang_vel_x``,
``proj_grav_z``, ``cmd_vx``) map to legs / waist / arms / imu / command / actions; anything else
(e.g. the synthetic ``x0``, ``v0``, ``u0``) maps to ``other``, never to an error.
"""

from __future__ import annotations

BODY_PARTS = ("legs", "waist", "arms", "imu", "command", "actions", "other")

_LEG_WORDS = ("hip", "knee", "ankle", "leg", "foot", "thigh", "shin", "calf")
_ARM_WORDS = ("shoulder", "elbow", "wrist", "arm", "hand")
_IMU_WORDS = ("base_ang_vel", "proj_grav", "gyro", "imu", "base_lin_acc", "accel", "orientation")


def body_part(name: str) -> str:
    """The body part of one dimension name; ``other`` when the name says nothing."""
    n = name.lower()
    if n.startswith("cmd_") or n.startswith("command"):
        return "command"
    if n.startswith("act_") or n.startswith("action"):
        return "actions"
    if any(w in n for w in _IMU_WORDS):
        return "imu"
    if "waist" in n or "torso" in n:
        return "waist"
    if any(w in n for w in _LEG_WORDS):
        return "legs"
    if any(w in n for w in _ARM_WORDS):
        return "arms"
    return "other"


def signal_kind(name: str) -> str:
    """position, velocity, action, gyro, gravity, command or other."""
    n = name.lower()
    if n.startswith("q_"):
        return "position"
    if n.startswith("dq_"):
        return "velocity"
    if n.startswith("act_"):
        return "action"
    if "ang_vel" in n or "gyro" in n:
        return "gyro"
    if "grav" in n:
        return "gravity"
    if n.startswith("cmd_"):
        return "command"
    return "other"


def side(name: str) -> str | None:
    """``left`` / ``right`` when the name says so."""
    n = name.lower()
    if "left" in n:
        return "left"
    if "right" in n:
        return "right"
    return None


def joint_of(name: str) -> str | None:
    """The joint a ``q_`` / ``dq_`` / ``act_`` name refers to, else None."""
    for prefix in ("q_", "dq_", "act_"):
        if name.startswith(prefix):
            return name[len(prefix):]
    return None
