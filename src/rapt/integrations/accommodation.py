"""Sensor-fault accommodation on a robot: the cause of an alarm from the physical checks.

:mod:`rapt.monitor.substitute` decides which channels to substitute and maps a cause to a
response (:class:`~rapt.monitor.substitute.ResponsePolicy`); the cause itself comes from the
diagnosis' physical consistency checks (:mod:`rapt.explain`), which sit above the deploy runtime.
This module joins the two for a control loop::

    cause, why = cause_at_detection(log_obs, log_act, schema, action_names, dt, alarm, policy)
    response = policy.response(cause)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rapt.channels import ChannelSchema
from rapt.monitor.substitute import ResponsePolicy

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


def cause_at_detection(obs: np.ndarray, actions: np.ndarray | None, schema: ChannelSchema,
                       action_names: list[str] | None, dt: float, alarm: int,
                       policy: ResponsePolicy, frozen: bool = False) -> tuple[str, list[str]]:  # fmt: skip
    """The cause of an alarm raised at step ``alarm``, from the log up to now.

    obs: (T, D) raw readings, physical units, columns as ``schema``; actions: (T, A). The checks
    leave out the log's last 0.3 s (where a fall or a stop shows), so call this about 0.5 s after
    the alarm. With under :data:`REFERENCE_S` of log before the alarm the checks cannot run and
    only ``frozen`` (a staleness flag) counts as evidence.
    """
    checks = None
    onset = max(0, alarm - int(round(ONSET_BEFORE_S / dt)))
    if alarm * dt >= REFERENCE_S:
        checks = physical_checks(obs, schema, actions, action_names, dt, alarm, onset)
    return policy.cause(checks, frozen)
