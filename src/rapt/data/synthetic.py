"""A small closed-loop system for tests and the quick demo: coupled oscillators under PD control.

Each of ``n_osc`` masses on springs is coupled to its neighbours and tracks a sinusoidal reference
with a PD controller that sees the (possibly corrupted) sensors, so observation faults change
what the controller does, as on a robot. Observation per step: positions, velocities, last action.
"""

from __future__ import annotations

import numpy as np

from rapt.data.episodes import NOMINAL, Episodes
from rapt.errors import DataError

FAULTS = ("bias", "freeze", "scale", "gain")
"""Sensor bias, frozen sensor channel, sensor scaling, actuator gain loss."""


def _one_episode(rng: np.random.Generator, steps: int, dt: float, n: int, fault: str):
    natural = np.linspace(0.5, 0.8, n) * rng.uniform(0.95, 1.05, n)  # Hz, like a robot's fixed physics
    w2 = (2 * np.pi * natural) ** 2
    amp, freq = rng.uniform(0.4, 0.8, n), rng.uniform(0.35, 0.5)
    phase = rng.uniform(0, 2 * np.pi, n)
    kp, kd, couple, damp = 20.0, 2.0, 4.0, 0.5
    x, v = rng.normal(0, 0.05, n), np.zeros(n)
    u = np.zeros(n)
    onset = int(rng.integers(int(0.3 * steps), int(0.7 * steps))) if fault != NOMINAL else -1
    j = int(rng.integers(n))  # faulted channel or actuator
    ch = int(rng.integers(2 * n))  # faulted sensor among positions and velocities
    bias = rng.choice([-1, 1]) * rng.uniform(0.25, 0.6)
    scale = rng.choice([rng.uniform(0.4, 0.65), rng.uniform(1.5, 2.2)])
    gain = rng.uniform(0.05, 0.3)
    frozen = None
    obs, act, clean = np.zeros((steps, 3 * n)), np.zeros((steps, n)), np.zeros((steps, 2 * n))
    for t in range(steps):
        sensed = np.concatenate([x, v]) + rng.normal(0, 0.01, 2 * n)
        clean[t] = sensed
        if t >= onset >= 0:
            if fault == "bias":
                sensed[ch] += bias
            elif fault == "scale":
                sensed[ch] *= scale
            elif fault == "freeze":
                frozen = sensed[ch] if frozen is None else frozen
                sensed[ch] = frozen
        obs[t] = np.concatenate([sensed, u])
        ref = amp * np.sin(2 * np.pi * freq * t * dt + phase)
        u = kp * (ref - sensed[:n]) - kd * sensed[n:] + rng.normal(0, 0.05, n)
        act[t] = u
        eff = u.copy()
        if fault == "gain" and t >= onset >= 0:
            eff[j] *= gain
        for _ in range(4):  # physics at 4x the control rate, semi-implicit Euler
            lap = np.roll(x, 1) - 2 * x + np.roll(x, -1)
            acc = -w2 * x - damp * v + couple * lap + eff + rng.normal(0, 0.2, n)
            v = v + acc * dt / 4
            x = x + v * dt / 4
    params = {"channel": ch, "actuator": j, "bias": bias, "scale": scale, "gain": gain}
    return obs.astype(np.float32), act.astype(np.float32), onset, params


def generate_oscillators(
    n_episodes: int,
    seconds: float = 10.0,
    fault: str = NOMINAL,
    n_osc: int = 4,
    dt: float = 0.02,
    seed: int = 0,
) -> Episodes:
    """Generate episodes; ``fault`` is ``"none"``, one of :data:`FAULTS`, or ``"all"`` (cycled).

    Episode ``i`` depends only on ``(seed, i)``, so sets are reproducible piece by piece.
    """
    if fault not in (NOMINAL, "all", *FAULTS):
        raise DataError(f"unknown synthetic fault {fault!r}; known: none, all, {', '.join(FAULTS)}")
    steps = int(round(seconds / dt))
    obs, acts, onsets, faults, meta, step_labels = [], [], [], [], [], []
    for i in range(n_episodes):
        rng = np.random.default_rng([seed, i])
        f = FAULTS[i % len(FAULTS)] if fault == "all" else fault
        o, a, t0, params = _one_episode(rng, steps, dt, n_osc, f)
        s = np.zeros(steps, np.int8)
        if t0 >= 0:
            s[t0:] = 1
        obs.append(o), acts.append(a), onsets.append(t0), faults.append(f)
        step_labels.append(s)
        meta.append({"seed": [seed, i], **(params if f != NOMINAL else {})})
    names = [f"x{k}" for k in range(n_osc)] + [f"v{k}" for k in range(n_osc)]
    names += [f"u{k}" for k in range(n_osc)]
    return Episodes(
        obs=obs,
        dim_names=names,
        actions=acts,
        action_names=[f"cmd{k}" for k in range(n_osc)],
        dt=dt,
        labels=[int(f != NOMINAL) for f in faults],
        onsets=onsets,
        faults=faults,
        step_labels=step_labels,
        meta=meta,
        source=f"synthetic-oscillators(seed={seed})",
    )
