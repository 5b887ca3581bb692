"""Unitree G1 29-DoF: joint order used by its policies and by the LowState motor slots 0-28."""

JOINTS = (
    "left_hip_pitch", "left_hip_roll", "left_hip_yaw", "left_knee", "left_ankle_pitch",
    "left_ankle_roll", "right_hip_pitch", "right_hip_roll", "right_hip_yaw", "right_knee",
    "right_ankle_pitch", "right_ankle_roll", "waist_yaw", "waist_roll", "waist_pitch",
    "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
    "left_wrist_roll", "left_wrist_pitch", "left_wrist_yaw", "right_shoulder_pitch",
    "right_shoulder_roll", "right_shoulder_yaw", "right_elbow", "right_wrist_roll",
    "right_wrist_pitch", "right_wrist_yaw",
)  # fmt: skip
"""The 29 joints in policy order (MJCF names add ``_joint``)."""

JOINT_BODY_PARTS: dict[str, str] = dict(
    [(j, "left_leg") for j in JOINTS[0:6]] + [(j, "right_leg") for j in JOINTS[6:12]]
    + [(j, "torso") for j in JOINTS[12:15]] + [(j, "left_arm") for j in JOINTS[15:22]]
    + [(j, "right_arm") for j in JOINTS[22:29]]
)  # fmt: skip
"""Joint -> body part (:data:`rapt.channels.BODY_PARTS`), by position in the policy order: slots
0-5 the left leg, 6-11 the right leg, 12-14 the waist (torso), 15-21 the left arm, 22-28 the
right arm."""


URDF_IN_HOLOSOMA = "data/robots/g1/g1_29dof.urdf"
"""Where the ``holosoma`` package (the ``sim`` extra) keeps the G1 29-DoF URDF."""


def installed_urdf():
    """Path of the G1 URDF of the installed ``holosoma`` package, or None when it is absent."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("holosoma")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / URDF_IN_HOLOSOMA
    return path if path.is_file() else None
