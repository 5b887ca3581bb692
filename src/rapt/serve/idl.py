"""DDS message types: Unitree's ``unitree_hg`` low-level interface and rapt's verdict.

The ``unitree_hg`` structs follow Unitree's published G1 / H1-2 interface (``unitree_hg::msg::
dds_``): the same type names, field order and field types, so that a real robot's ``rt/lowstate``
and ``rt/lowcmd`` match them. Written here from the interface description: the SDK 2
documentation's IDL (``octet`` for the 1-byte fields) and the ``unitree_hg`` message files of
Unitree's ROS 2 package (which list the motor structs' fields as below; the documentation page
shows the unitree_go motor fields there). ``octet`` and ``uint8`` put the same byte on the wire.

Byte layout of the C structs (natural alignment, what the CRC covers, see :mod:`rapt.serve.crc`)::

    MotorCmd_   28 B   mode u8 | pad 3 | q dq tau kp kd f32 | reserve u32
    LowCmd_   1004 B   mode_pr u8 | mode_machine u8 | pad 2 | MotorCmd_[35] | reserve u32[4] | crc
    MotorState_ 56 B   mode u8 | pad 3 | q dq ddq tau_est f32 | temperature i16[2] | vol f32
                       | sensor u32[2] | motorstate u32 | reserve u32[4]
    IMUState_   56 B   quaternion f32[4] (w x y z) | gyroscope f32[3] | accelerometer f32[3]
                       | rpy f32[3] | temperature i16 | pad 2
    LowState_ 2092 B   version u32[2] | mode_pr u8 | mode_machine u8 | pad 2 | tick u32
                       | IMUState_ | MotorState_[35] | wireless_remote u8[40] | reserve u32[4] | crc
"""

# no "from __future__ import annotations": cyclonedds reads the annotations as types

from dataclasses import dataclass, field

from rapt._deps import require

require("cyclonedds", extra="dds", purpose="rapt serve (the robot's DDS bus)")

from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import (  # noqa: E402
    array,
    byte,
    float32,
    float64,
    int16,
    int32,
    int64,
    sequence,
    uint32,
)

N_MOTORS = 35
"""Motor slots in ``LowState_`` / ``LowCmd_`` (the 29-DoF G1 uses 0-28)."""


def _zeros(n: int, value=0):
    return field(default_factory=lambda: [value] * n)


@dataclass
class MotorCmd_(IdlStruct, typename="unitree_hg.msg.dds_.MotorCmd_"):
    """One motor's command: the driver applies tau + kp (q - q_m) + kd (dq - dq_m)."""

    mode: byte = 0
    q: float32 = 0.0
    dq: float32 = 0.0
    tau: float32 = 0.0
    kp: float32 = 0.0
    kd: float32 = 0.0
    reserve: uint32 = 0


@dataclass
class MotorState_(IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
    """One motor's measured state (rad, rad/s, N m)."""

    mode: byte = 0
    q: float32 = 0.0
    dq: float32 = 0.0
    ddq: float32 = 0.0
    tau_est: float32 = 0.0
    temperature: array[int16, 2] = _zeros(2)
    vol: float32 = 0.0
    sensor: array[uint32, 2] = _zeros(2)
    motorstate: uint32 = 0
    reserve: array[uint32, 4] = _zeros(4)


@dataclass
class IMUState_(IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
    """The pelvis IMU: quaternion (w, x, y, z), gyroscope (rad/s, body frame), accelerometer."""

    quaternion: array[float32, 4] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    gyroscope: array[float32, 3] = _zeros(3, 0.0)
    accelerometer: array[float32, 3] = _zeros(3, 0.0)
    rpy: array[float32, 3] = _zeros(3, 0.0)
    temperature: int16 = 0


@dataclass
class LowState_(IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
    """``rt/lowstate``: what the robot publishes (500 Hz on a G1)."""

    version: array[uint32, 2] = _zeros(2)
    mode_pr: byte = 0
    mode_machine: byte = 0
    tick: uint32 = 0
    imu_state: IMUState_ = field(default_factory=IMUState_)
    motor_state: array[MotorState_, N_MOTORS] = field(
        default_factory=lambda: [MotorState_() for _ in range(N_MOTORS)]
    )
    wireless_remote: array[byte, 40] = _zeros(40)
    reserve: array[uint32, 4] = _zeros(4)
    crc: uint32 = 0


@dataclass
class LowCmd_(IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
    """``rt/lowcmd``: what the policy sends (the robot drops a command whose CRC is wrong)."""

    mode_pr: byte = 0
    mode_machine: byte = 0
    motor_cmd: array[MotorCmd_, N_MOTORS] = field(
        default_factory=lambda: [MotorCmd_() for _ in range(N_MOTORS)]
    )
    reserve: array[uint32, 4] = _zeros(4)
    crc: uint32 = 0


@dataclass
class Verdict_(IdlStruct, typename="rapt_msgs.msg.dds_.Verdict_"):
    """``rt/rapt/verdict``: one monitor verdict per monitor tick, or a watchdog verdict.

    ``state_tick`` is the ``tick`` of the LowState_ judged (0 for a watchdog verdict);
    ``state_stamp_ns`` its DDS source timestamp. ``gate_names`` / ``gate_risks`` carry every
    gate the monitor reports (1.0 is the decision boundary). ``data_quality`` is empty when the
    input was good; otherwise it says what was wrong (``stale: ...``, ``crc: ...``, or the
    monitor's own reason for NaN / Inf input). Counters run since ``rapt serve`` started:
    ``deadline_misses`` counts verdicts published more than one monitor period after their state
    arrived, ``late_commands`` ticks scored with the previous LowCmd_ because none answered in time.
    """

    seq: uint32 = 0
    state_tick: uint32 = 0
    state_stamp_ns: int64 = 0
    t: uint32 = 0
    """Monitor steps since its last reset (the monitor resets after every gap)."""
    risk: float64 = 0.0
    is_anomaly: bool = False
    warmup: bool = False
    alarm_latched: bool = False
    gate_names: sequence[str] = field(default_factory=list)
    gate_risks: sequence[float64] = field(default_factory=list)
    triggered: sequence[str] = field(default_factory=list)
    data_quality: str = ""
    states_received: uint32 = 0
    bad_messages: uint32 = 0
    deadline_misses: uint32 = 0
    late_commands: uint32 = 0
    step_us: float32 = 0.0


@dataclass
class Alarm_(IdlStruct, typename="rapt_msgs.msg.dds_.Alarm_"):
    """``rt/rapt/alarm``: raised once on a latched alarm (transient-local: late joiners see it)."""

    raised: bool = False
    seq: uint32 = 0
    risk: float64 = 0.0
    reason: str = ""


# ROS 2 types as rmw_cyclonedds names them on the wire: a ROS 2 node on the same domain reads
# ``rt/diagnostics`` as /diagnostics and ``rt/cmd_vel`` as /cmd_vel.


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces.msg.dds_.Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header_(IdlStruct, typename="std_msgs.msg.dds_.Header_"):
    stamp: Time_ = field(default_factory=Time_)
    frame_id: str = ""


@dataclass
class KeyValue_(IdlStruct, typename="diagnostic_msgs.msg.dds_.KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus_(IdlStruct, typename="diagnostic_msgs.msg.dds_.DiagnosticStatus_"):
    """level: 0 OK, 1 WARN, 2 ERROR, 3 STALE (ROS 2 ``byte``, IDL octet)."""

    level: byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue_] = field(default_factory=list)


@dataclass
class DiagnosticArray_(IdlStruct, typename="diagnostic_msgs.msg.dds_.DiagnosticArray_"):
    header: Header_ = field(default_factory=Header_)
    status: sequence[DiagnosticStatus_] = field(default_factory=list)


@dataclass
class Vector3_(IdlStruct, typename="geometry_msgs.msg.dds_.Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Twist_(IdlStruct, typename="geometry_msgs.msg.dds_.Twist_"):
    """``rt/cmd_vel``: the operator's velocity command (vx, vy in m/s, yaw rate in rad/s)."""

    linear: Vector3_ = field(default_factory=Vector3_)
    angular: Vector3_ = field(default_factory=Vector3_)
