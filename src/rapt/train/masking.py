"""Random channel masking for cross-channel reconstruction (``ModelConfig.channel_mask``).

A monitor that substitutes a faulty sensor feeds its model the prediction for it, so the model
runs open loop on that channel and drifts with its own past. A model trained with channels
hidden at times, and told which (a mask indicator input), instead learns to correct such a
stand-in from the other channels. Per training window, with probability ``TrainConfig.mask_prob``,
one channel group (two, a quarter of the time) is hidden from a random step to the window's
end: its normalised input drifts from the truth as a random walk (step
``TrainConfig.mask_drift``: an open-loop prediction's error grows so), the indicator is set, and
the target keeps the true values. In deployment the substituted channels carry the monitor's own
prediction with the indicator set (``Monitor.step(..., missing=...)``). Groups follow
what a deployment substitutes together: the readings of one joint, the vector sensors of one
device (an IMU's gyro and gravity direction); commands and last actions are never hidden.
Without a schema every dimension is its own group.
"""

from __future__ import annotations

import numpy as np

from rapt.channels import ChannelSchema

JOINT_ROLES = ("joint_pos", "joint_vel", "joint_torque")
DEVICE_ROLES = ("gyro", "gravity", "orientation", "linear_acc")
NEVER_MISSING = ("command", "last_action")
"""Roles that are the controller's own numbers, not sensor readings: never hidden."""


def mask_groups(dim_names: list[str], schema: ChannelSchema | None) -> list[np.ndarray]:
    """The channel groups hidden together in training (indices into ``dim_names``)."""
    if schema is None:
        return [np.array([j]) for j in range(len(dim_names))]
    keys: dict[tuple[str, str], list[int]] = {}
    for j, c in enumerate(schema.channels):
        if c.role in NEVER_MISSING:
            continue
        if c.role in JOINT_ROLES and c.joint:
            key = ("joint", c.joint)
        elif c.role in DEVICE_ROLES:
            key = ("device", c.group or c.role)
        else:
            key = ("channel", c.name)
        keys.setdefault(key, []).append(j)
    return [np.array(v) for v in keys.values()]


class ChannelMasker:
    """Draws the (B, S, D) mask indicators of a training batch."""

    def __init__(self, groups: list[np.ndarray], obs_dim: int, prob: float) -> None:
        self.groups, self.obs_dim, self.prob = groups, obs_dim, prob

    def sample(self, rng: np.random.Generator, batch: int, span: int) -> np.ndarray:
        ind = np.zeros((batch, span, self.obs_dim), np.float32)
        if not self.groups:
            return ind
        for b in range(batch):
            if rng.random() >= self.prob:
                continue
            k = min(len(self.groups), 1 if rng.random() < 0.75 else 2)
            start = int(rng.integers(0, span))
            for g in rng.choice(len(self.groups), size=k, replace=False):
                ind[b, start:, self.groups[g]] = 1.0
        return ind
