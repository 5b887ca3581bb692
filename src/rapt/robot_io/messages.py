"""ROS 2 message definitions (``.msg`` text) that rapt reads and writes, and a CDR codec.

The texts follow the ROS 2 concatenated-definition convention used in MCAP ``ros2msg`` schemas:
the main type first, then each dependency after a separator line and ``MSG: pkg/Type``. Robot
logs carry their own schemas; these are used to *write* files (tests, exports, annotations) and
to register types with ``rosbags`` when a bag does not embed them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rapt._deps import require

SEP = "=" * 80

# --- unitree_hg (Unitree G1/H1-2 low-level state), as in unitree_ros2 unitree_hg/msg ---------
IMU_STATE = """\
float32[4] quaternion
float32[3] gyroscope
float32[3] accelerometer
float32[3] rpy
int16 temperature
"""
"""IMUState: quaternion (w, x, y, z), gyroscope rad/s body frame, accelerometer m/s^2, rpy rad."""

MOTOR_STATE = """\
uint8 mode
float32 q
float32 dq
float32 ddq
float32 tau_est
int16[2] temperature
float32 vol
uint32[2] sensor
uint32 motorstate
uint32[4] reserve
"""
"""MotorState: q rad, dq rad/s, ddq rad/s^2, tau_est N m."""

LOW_STATE = """\
uint32[2] version
uint8 mode_pr
uint8 mode_machine
uint32 tick
IMUState imu_state
MotorState[35] motor_state
uint8[40] wireless_remote
uint32[4] reserve
uint32 crc
"""
"""LowState: 35 motor slots; the 29-DoF G1 uses slots 0-28 in its joint order."""

# --- standard messages --------------------------------------------------------------------
TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
TWIST = "Vector3 linear\nVector3 angular\n"
MULTI_ARRAY_DIMENSION = "string label\nuint32 size\nuint32 stride\n"
MULTI_ARRAY_LAYOUT = "MultiArrayDimension[] dim\nuint32 data_offset\n"
FLOAT32_MULTI_ARRAY = "MultiArrayLayout layout\nfloat32[] data\n"
KEY_VALUE = "string key\nstring value\n"
DIAGNOSTIC_STATUS = """\
byte OK=0
byte WARN=1
byte ERROR=2
byte STALE=3
byte level
string name
string message
string hardware_id
KeyValue[] values
"""
DIAGNOSTIC_ARRAY = "std_msgs/Header header\nDiagnosticStatus[] status\n"

# --- rapt's own verdict message --------------------------------------------------------------
VERDICT = """\
# One monitor decision. Risks are 1.0 at the decision boundary.
uint32 step
bool is_anomaly
bool warmup
float64 risk
float64 local
float64 global
float64 range
string gate
string[] triggered
string data_quality
string[] dim_names
float32[] scores
"""

DEFINITIONS: dict[str, tuple[str, list[str]]] = {
    "unitree_hg/msg/IMUState": (IMU_STATE, []),
    "unitree_hg/msg/MotorState": (MOTOR_STATE, []),
    "unitree_hg/msg/LowState": (
        LOW_STATE,
        ["unitree_hg/msg/IMUState", "unitree_hg/msg/MotorState"],
    ),
    "builtin_interfaces/msg/Time": (TIME, []),
    "std_msgs/msg/Header": (HEADER, ["builtin_interfaces/msg/Time"]),
    "geometry_msgs/msg/Vector3": (VECTOR3, []),
    "geometry_msgs/msg/Twist": (TWIST, ["geometry_msgs/msg/Vector3"]),
    "std_msgs/msg/MultiArrayDimension": (MULTI_ARRAY_DIMENSION, []),
    "std_msgs/msg/MultiArrayLayout": (MULTI_ARRAY_LAYOUT, ["std_msgs/msg/MultiArrayDimension"]),
    "std_msgs/msg/Float32MultiArray": (
        FLOAT32_MULTI_ARRAY,
        ["std_msgs/msg/MultiArrayLayout", "std_msgs/msg/MultiArrayDimension"],
    ),
    "diagnostic_msgs/msg/KeyValue": (KEY_VALUE, []),
    "diagnostic_msgs/msg/DiagnosticStatus": (DIAGNOSTIC_STATUS, ["diagnostic_msgs/msg/KeyValue"]),
    "diagnostic_msgs/msg/DiagnosticArray": (
        DIAGNOSTIC_ARRAY,
        [
            "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time",
            "diagnostic_msgs/msg/DiagnosticStatus",
            "diagnostic_msgs/msg/KeyValue",
        ],
    ),
    "rapt_msgs/msg/Verdict": (VERDICT, []),
}
"""Full type name -> (own .msg text, dependency types in the order they are appended)."""


def short_name(full: str) -> str:
    """``unitree_hg/msg/LowState`` -> ``unitree_hg/LowState`` (the MCAP schema spelling)."""
    pkg, _, name = full.split("/")
    return f"{pkg}/{name}"


def schema_text(full: str) -> str:
    """The concatenated definition of ``full`` with its dependencies, for an MCAP schema."""
    if full not in DEFINITIONS:
        raise KeyError(f"no built-in definition for {full!r}; known: {', '.join(DEFINITIONS)}")
    text, deps = DEFINITIONS[full]
    parts = [text]
    for dep in deps:
        parts.append(f"{SEP}\nMSG: {short_name(dep)}\n{DEFINITIONS[dep][0]}")
    return "\n".join(parts)


def encoder(full: str) -> Callable[[Any], bytes]:
    """A function that encodes a dict (or object) of type ``full`` to CDR bytes."""
    require("mcap_ros2", extra="robot", purpose="writing ROS 2 messages to MCAP")
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(short_name(full), schema_text(full))[short_name(full)]
