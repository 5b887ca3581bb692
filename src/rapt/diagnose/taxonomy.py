"""The root-cause taxonomy: 21 classes by default, or a user's JSON list.

The paper's supplementary taxonomy is not available; this default covers every cause the paper
names (terrain and contact, collisions and pushes, payload, sensor corruption, latency, actuator
faults, initialisation, controller configuration, self-collision) plus the command, policy and
communication causes a deployed robot meets. ``family`` groups classes for coarse scoring.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from rapt.errors import ConfigError


@dataclass(frozen=True)
class Cause:
    """One class of the taxonomy; ``id`` is the number a diagnosis answers with."""

    id: int
    key: str
    name: str
    description: str
    family: str = "other"


_DEFAULT = [
    ("terrain_contact", "Terrain or contact change", "slippery, soft or uneven ground; foot contact lost or changed", "environment"),
    ("external_push", "External collision or push", "an impulse from a person or object; short, whole-body, IMU first", "environment"),
    ("payload_mismatch", "Payload or mass mismatch", "carried mass or centre of mass differs from training; persistent posture change", "environment"),
    ("sensor_noise", "Sensor noise", "readings much noisier than nominal; high-frequency content rises", "sensor"),
    ("sensor_bias", "Sensor bias or drift", "a reading offset by a constant or a slowly growing amount", "sensor"),
    ("frozen_sensor", "Frozen sensor", "a reading stops changing (stale driver, cable)", "sensor"),
    ("sensor_scaling", "Sensor scaling error", "a reading multiplied by a wrong factor (calibration, units)", "sensor"),
    ("swapped_channels", "Swapped sensor channels", "two channels exchanged, often a left/right pair", "sensor"),
    ("imu_frame", "IMU frame misalignment", "IMU mounted or configured in a rotated frame; gravity direction off", "sensor"),
    ("action_latency", "Action latency", "commands reach the actuators late; oscillation, phase lag", "latency"),
    ("observation_latency", "Observation latency", "the policy sees stale observations; oscillation, phase lag", "latency"),
    ("actuator_gain_loss", "Actuator gain loss", "a joint produces less torque than commanded (weak motor, PD gain drop)", "actuator"),
    ("motor_failure", "Motor failure", "a joint produces no torque; it goes limp or is dragged", "actuator"),
    ("actuator_dynamics", "Actuator dynamics mismatch", "torque lag, extra friction or damping in joints", "actuator"),
    ("initialisation_error", "Initialisation error", "the episode starts outside the trained initial states", "init"),
    ("controller_config", "Controller configuration error", "wrong PD gains, action scale or default pose in the deployed config", "config"),
    ("self_collision", "Self-collision", "limbs hit each other or the body", "environment"),
    ("joint_limit_saturation", "Joint or torque limit saturation", "joints pinned at position limits or torques saturated", "actuator"),
    ("command_out_of_range", "Command out of range", "the task command is outside or changes faster than in training", "task"),
    ("policy_out_of_distribution", "Policy out of distribution", "the policy's own behaviour is unfamiliar without a hardware cause", "task"),
    ("communication_dropout", "Communication dropout", "messages lost or repeated between controller, sensors and drives", "sensor"),
]

DEFAULT_TAXONOMY: list[Cause] = [Cause(i + 1, *row) for i, row in enumerate(_DEFAULT)]

SIM_ALTERNATIVE_TO_CAUSE = {
    "push_arm": "external_push", "payload_arm": "payload_mismatch",
    "friction_sole": "terrain_contact", "gain_torque_limit": "actuator_gain_loss",
    "motor_locked": "motor_failure", "motor_deadband": "actuator_dynamics",
    "action_latency_jitter": "action_latency", "obs_latency_joints": "observation_latency",
    "sensor_noise_spikes": "sensor_noise", "sensor_bias_imu": "sensor_bias",
    "frozen_sensor_zero": "frozen_sensor", "obs_swap_policy": "swapped_channels",
    "init_state_arms": "initialisation_error",
}
"""The simulator's second fault implementations (``rapt.sim.faults.ALT_FAULTS``; a test keeps the
two equal) -> the cause of their category. A diagnosis model may train on those in
:data:`TRAINABLE_ALTERNATIVES`, never on the others."""
TRAINABLE_ALTERNATIVES = frozenset({"push_arm", "friction_sole", "motor_locked",
                                    "action_latency_jitter", "sensor_noise_spikes",
                                    "frozen_sensor_zero", "init_state_arms"})  # fmt: skip
"""The second implementations a diagnosis model may train on: every other one in the simulator's
registry order, from the first (a test keeps the rule). The other six (payload on an arm, gain
loss as a torque limit, a torque dead band, latency of the joints only, an IMU offset, a swap in
the policy input) stay out of every training set: they measure transfer to an implementation
never seen."""
SIM_FAULT_TO_CAUSE = {
    "friction": "terrain_contact", "push": "external_push", "payload": "payload_mismatch",
    "sensor_noise": "sensor_noise", "sensor_bias": "sensor_bias", "frozen_sensor": "frozen_sensor",
    "obs_scaling": "sensor_scaling", "obs_swap": "swapped_channels", "imu_frame": "imu_frame",
    "action_latency": "action_latency", "obs_latency": "observation_latency",
    "gain": "actuator_gain_loss", "motor_failure": "motor_failure",
    "motor_dynamics": "actuator_dynamics", "init_state": "initialisation_error",
    **SIM_ALTERNATIVE_TO_CAUSE,
    # the synthetic oscillators of rapt.data.synthetic
    "bias": "sensor_bias", "freeze": "frozen_sensor", "scale": "sensor_scaling",
}
"""Recorded fault category (simulator and synthetic) -> taxonomy key, for evaluation."""


def load_taxonomy(path: str | os.PathLike | None = None) -> list[Cause]:
    """The default taxonomy, or a JSON list of ``{"name", "description"[, "key", "id", "family"]}``
    objects (or plain strings) from ``path``; ids default to 1..N in file order."""
    if path is None:
        return list(DEFAULT_TAXONOMY)
    p = Path(path)
    try:
        rows = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"taxonomy {p}: cannot read a JSON list ({exc}); give a file holding "
                          '[{"name": ..., "description": ...}, ...]') from exc
    if not isinstance(rows, list) or len(rows) < 2:
        raise ConfigError(f"taxonomy {p}: expected a JSON list of at least 2 causes")
    causes = []
    for i, row in enumerate(rows):
        row = {"name": row} if isinstance(row, str) else row
        if not isinstance(row, dict) or "name" not in row:
            raise ConfigError(f"taxonomy {p}: entry {i} ({row!r}) needs a 'name'")
        name = str(row["name"])
        key = str(row.get("key") or name.lower().replace(" ", "_"))
        causes.append(Cause(int(row.get("id", i + 1)), key, name, str(row.get("description", "")),
                            str(row.get("family", "other"))))
    ids = [c.id for c in causes]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"taxonomy {p}: duplicate ids {sorted(ids)}; make each id unique")
    return causes


def cause_by_key(taxonomy: list[Cause], key: str) -> Cause | None:
    return next((c for c in taxonomy if c.key == key), None)
