"""The fault interface the rollout loop calls into.

A fault is sampled once per episode: a ``severity`` s ∈ [0, 1] maps linearly onto its documented
parameter range (s = 0 the mildest, s = 1 the worst), discrete choices (which joint, which sensor)
come from the fault's own random stream, so a faulted episode and the nominal episode with the same
seed are identical up to the onset step.

Timeline of one control step ``t`` (50 Hz) and where each hook acts::

    begin(t)            physics / actuator changes at t == onset (mass, friction, gains)
    sense(reading, t)   observation faults: what the POLICY (and the monitor) sees
    policy -> action
    command(action, t)  action faults: latency
    4 x physics step:   torque(tau, t)  actuator faults;  wrench(t)  external pushes
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from rapt.sim.sensors import Reading


def lerp(lo: float, hi: float, s: float) -> float:
    return float(lo + (hi - lo) * s)


class Fault:
    """Base class: every hook is a no-op; subclasses override what they corrupt.

    Attributes:
        onset: first control step at which the fault acts.
        severity: s ∈ [0, 1] that chose the parameters.
        params: JSON-serialisable sampled parameters (recorded in the episode meta).
    """

    name: ClassVar[str] = ""
    kind: ClassVar[str] = ""  # physics | actuator | action | observation | init
    ranges: ClassVar[str] = ""  # human-readable parameter ranges for the docs table

    def __init__(self, onset: int, severity: float, params: dict[str, Any]):
        self.onset = int(onset)
        self.severity = float(severity)
        self.params = params
        self.sim = None

    @classmethod
    def sample_params(cls, s: float, rng: np.random.Generator) -> dict[str, Any]:
        raise NotImplementedError

    def bind(self, sim) -> None:
        """Called once before the episode with the running simulation (model, data, gains)."""
        self.sim = sim

    def active(self, t: int) -> bool:
        """Whether step ``t`` is faulted (its per-step label)."""
        return t >= self.onset

    def init_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Modify the initial state in place (initial-state faults)."""

    def begin(self, t: int) -> None:
        """Start of control step ``t``."""

    def sense(self, r: Reading, t: int) -> Reading:
        """The reading the policy receives at step ``t`` (called every step, also before onset)."""
        return r

    def command(self, action: np.ndarray, t: int) -> np.ndarray:
        """The action that reaches the joints at step ``t`` (called every step)."""
        return action

    def torque(self, tau: np.ndarray, t: int) -> np.ndarray:
        """Joint torques (29,) of one physics step of control step ``t`` (called every substep)."""
        return tau

    def wrench(self, t: int) -> tuple[int, np.ndarray] | None:
        """(body id, (6,) force+torque in world frame) applied during step ``t``, or None."""
        return None

    def record(self) -> dict[str, Any]:
        return {"fault": self.name, "onset": self.onset, "severity": self.severity, **self.params}
