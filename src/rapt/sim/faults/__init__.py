"""The paper's 15 fault categories, injected in closed loop from a random onset.

``make_fault(name, rng, n_steps)`` samples one (a standard fault of :data:`FAULTS`, or a second
implementation of :data:`ALT_FAULTS`, see :mod:`rapt.sim.faults.alternative`): severity
s ~ U[0, 1] (or given), parameters from the category's documented range, onset uniform in
[25 %, 60 %] of the episode (step 0 for ``init_state`` and ``init_state_arms``).
"""

from __future__ import annotations

import numpy as np

from rapt.errors import ConfigError
from rapt.sim.faults.actuator import ActionLatency, Gain, MotorDynamics, MotorFailure
from rapt.sim.faults.alternative import ALT_FAULT_TYPES, AltFault
from rapt.sim.faults.base import Fault
from rapt.sim.faults.physical import Friction, InitState, Payload, Push
from rapt.sim.faults.sensor import (
    FrozenSensor,
    ImuFrame,
    ObsLatency,
    ObsScaling,
    ObsSwap,
    SensorBias,
    SensorNoise,
)

FAULT_TYPES: dict[str, type[Fault]] = {
    c.name: c
    for c in (
        Push, Payload, Friction, Gain, MotorFailure, MotorDynamics, ActionLatency, ObsLatency,
        SensorNoise, SensorBias, FrozenSensor, ObsScaling, ObsSwap, ImuFrame, InitState,
    )
}  # fmt: skip
FAULTS = tuple(FAULT_TYPES)
"""The 15 fault names, in a fixed order (``all``; published seeds depend on it)."""
ALT_FAULTS = tuple(ALT_FAULT_TYPES)
"""Second implementations of the categories (``alt``), in a fixed order; each record names its
``category`` (a name of :data:`FAULTS`) and ``implementation``. Never in a training library."""
ALL_FAULT_TYPES: dict[str, type[Fault]] = {**FAULT_TYPES, **ALT_FAULT_TYPES}
ONSET_RANGE = (0.25, 0.6)
"""Onset as a fraction of the episode length."""


def parse_faults(spec: str) -> list[str]:
    """``none`` -> [], ``all`` -> the 15 standard faults, ``alt`` -> every second implementation,
    ``push,payload_arm`` -> those; unknown names raise."""
    spec = spec.strip()
    if spec in ("", "none"):
        return []
    if spec == "all":
        return list(FAULTS)
    if spec == "alt":
        return list(ALT_FAULTS)
    names = [s.strip() for s in spec.split(",") if s.strip()]
    for n in names:
        if n not in ALL_FAULT_TYPES:
            raise ConfigError(f"unknown fault {n!r}; known: {', '.join(FAULTS)} (or 'none', "
                              f"'all'; second implementations: {', '.join(ALT_FAULTS)}, 'alt')")
    return names


def make_fault(
    name: str,
    rng: np.random.Generator,
    n_steps: int,
    onset: int | None = None,
    severity: float | None = None,
) -> Fault:
    """Sample a fault of category ``name`` for an episode of ``n_steps`` control steps."""
    parse_faults(name)
    cls = ALL_FAULT_TYPES[name]
    s = float(rng.uniform()) if severity is None else float(severity)
    if not 0.0 <= s <= 1.0:
        raise ConfigError(f"severity={s!r} must be in [0, 1]")
    params = cls.sample_params(s, rng)
    lo, hi = (int(f * n_steps) for f in ONSET_RANGE)
    t0 = int(rng.integers(lo, max(hi, lo + 1))) if onset is None else int(onset)
    if cls.kind == "init":
        t0 = 0
    if not 0 <= t0 < n_steps:
        raise ConfigError(f"onset={t0} must be a step in [0, {n_steps})")
    return cls(t0, s, params)


__all__ = ["ALL_FAULT_TYPES", "ALT_FAULTS", "ALT_FAULT_TYPES", "AltFault", "FAULTS", "FAULT_TYPES",
           "Fault", "make_fault", "parse_faults"]
