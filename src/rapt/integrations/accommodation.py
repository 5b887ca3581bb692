"""Sensor-fault accommodation on a robot: the cause of an alarm from the physical checks.

:mod:`rapt.monitor.substitute` decides which channels to substitute and maps a cause to a
response (:class:`~rapt.monitor.substitute.ResponsePolicy`); the cause itself comes from the
diagnosis' physical consistency checks (:mod:`rapt.explain`), which sit above the deploy runtime.
This module joins the two for a control loop::

    cause, why = cause_at_detection(log_obs, log_act, schema, action_names, dt, alarm, policy)
    response = policy.response(cause)

:func:`evidence_at_detection` also returns the sensor channels the checks blame (the IMU on a
gravity jump without angular rate or a changed gyro offset; a swapped pair's or a jumping joint's
readings; frozen channels), so a ``substitute`` response replaces them even when the monitor
named others. Which source replaces them is the substitution's (``SubstitutionConfig``): with an
estimate attached (:mod:`rapt.monitor.orientation` for the IMU), the IMU channels come from it
and the joints from the monitor's prediction (:data:`SOURCE_BY_ROLE`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rapt.channels import ChannelSchema
from rapt.monitor.substitute import ResponsePolicy

SOURCE_BY_ROLE = {"gyro": "estimate", "gravity": "estimate", "orientation": "prediction",
                  "linear_acc": "prediction", "joint_pos": "prediction",
                  "joint_vel": "prediction", "joint_torque": "prediction"}  # fmt: skip
"""The source of a substituted channel per role under the default table (sensor ->
``substitute``) and ``SubstitutionConfig.estimate_roles``, when an estimate of the IMU is
attached; without one every role comes from the prediction."""

REFERENCE_S = 2.5
"""Log needed before an alarm: the checks compare against a reference window of at least 1.5 s
that starts 0.5 s into the log and ends 0.2 s before the assumed onset."""
ONSET_BEFORE_S = 0.2
"""The fault is assumed to have begun this long before the alarm."""


def physical_checks(obs: np.ndarray, schema: ChannelSchema, actions: np.ndarray | None,
                    action_names: list[str] | None, dt: float, detection: int,
                    onset: int) -> dict[str, Any]:  # fmt: skip
    """The physical consistency checks over a log (adapter: the one place that imports them;
    they find their channels by role in ``schema``)."""
    from rapt.explain.physical import physical_checks as by_role

    return by_role(obs, schema, actions, action_names, dt, detection, onset)


def channels_named(checks: dict[str, Any] | None, schema: ChannelSchema,
                   policy: ResponsePolicy) -> list[str]:  # fmt: skip
    """The sensor channels the physical checks blame, by the thresholds of ``policy``: the IMU's
    (``gyro`` and ``gravity`` roles) on a gravity jump without angular rate or a changed gyro
    offset; both readings of each joint of a swapped pair and of a joint whose position jumps
    without velocity; the frozen channels."""
    if not checks:
        return []
    out: list[str] = []
    imu = checks.get("imu") or {}
    jump = (imu.get("jump") or 0) >= policy.jump and (imu.get("isolation") or 0) >= 2.0
    if jump or (imu.get("gyro_offset") or 0) >= policy.gyro_offset:
        out += [c.name for c in schema.channels if c.role in ("gyro", "gravity")]
    joints: list[str] = []
    pv = checks.get("position_velocity") or {}
    if (pv.get("swap") or {}).get("size", 0.0) >= policy.jump:
        joints += list(pv["swap"]["pair"])
    for row in pv.get("coordinates", []):
        if (row.get("jump") or 0) >= policy.jump and (row.get("isolation") or 0) >= 2.0:
            joints.append(row["name"])
    out += [c.name for c in schema.channels
            if c.joint in joints and c.role in ("joint_pos", "joint_vel")]  # fmt: skip
    out += [r["name"] for r in checks.get("frozen") or [] if r["name"] in schema.names]
    return list(dict.fromkeys(out))


def evidence_at_detection(obs: np.ndarray, actions: np.ndarray | None, schema: ChannelSchema,
                          action_names: list[str] | None, dt: float, alarm: int,
                          policy: ResponsePolicy,
                          frozen: bool = False) -> tuple[str, list[str], list[str]]:  # fmt: skip
    """:func:`cause_at_detection`, and the sensor channels the checks blame
    (:func:`channels_named`)."""
    checks = None
    onset = max(0, alarm - int(round(ONSET_BEFORE_S / dt)))
    if alarm * dt >= REFERENCE_S:
        checks = physical_checks(obs, schema, actions, action_names, dt, alarm, onset)
    cause, why = policy.cause(checks, frozen)
    return cause, why, channels_named(checks, schema, policy)


def cause_at_detection(obs: np.ndarray, actions: np.ndarray | None, schema: ChannelSchema,
                       action_names: list[str] | None, dt: float, alarm: int,
                       policy: ResponsePolicy, frozen: bool = False) -> tuple[str, list[str]]:  # fmt: skip
    """The cause of an alarm raised at step ``alarm``, from the log up to now.

    obs: (T, D) raw readings, physical units, columns as ``schema``; actions: (T, A). The checks
    leave out the log's last 0.3 s (where a fall or a stop shows), so call this about 0.5 s after
    the alarm. With under :data:`REFERENCE_S` of log before the alarm the checks cannot run and
    only ``frozen`` (a staleness flag) counts as evidence.
    """
    return evidence_at_detection(obs, actions, schema, action_names, dt, alarm, policy, frozen)[:2]
