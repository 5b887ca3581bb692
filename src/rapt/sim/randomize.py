"""Nominal variation, like the policies' own training randomisation, so nominal data is realistic.

Per episode: floor friction, PD gain scales, link masses, base mass and centre of mass, action delay
(0 or 1 step) and a schedule of small pushes. Per step: uniform sensor noise. Switch it all off with
``Randomization(enabled=False)`` for deterministic, noise-free episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rapt.sim.scene import CONTROL_DT

_RANDOMIZED_LINKS = ("pelvis", "left_hip_pitch_link", "left_hip_roll_link", "left_hip_yaw_link",
                     "left_knee_link", "right_hip_pitch_link", "right_hip_roll_link",
                     "right_hip_yaw_link", "right_knee_link")  # fmt: skip


@dataclass(frozen=True)
class Randomization:
    """Ranges of the nominal variation. Training used wider pushes (1 m/s); ours are smaller."""

    enabled: bool = True
    """False: nominal model, no noise, no pushes, no delay."""
    friction: tuple[float, float] = (0.6, 1.25)
    """Floor friction coefficient (nominal MJCF value 0.8)."""
    gain_scale: tuple[float, float] = (0.9, 1.1)
    """Factor on kp and kd, per joint."""
    link_mass_scale: tuple[float, float] = (0.95, 1.1)
    """Factor on the pelvis, hip and knee link masses."""
    base_mass_kg: tuple[float, float] = (-1.0, 2.0)
    """Mass added to the torso."""
    com_offset_m: float = 0.03
    """Torso centre-of-mass shift, uniform in ±this per axis."""
    action_delay_p: float = 0.5
    """Probability of a one-step action delay."""
    extra_action_delay: int = 0
    """Control steps of action delay added to every episode (a shifted deployment domain)."""
    push_mps: float = 0.3
    """Largest horizontal velocity change of a nominal push."""
    push_interval_s: tuple[float, float] = (5.0, 10.0)
    noise_gyro: float = 0.05
    noise_q: float = 0.01
    noise_dq: float = 0.1
    """Uniform sensor noise half-widths: rad/s, rad, rad/s."""


NO_RANDOMIZATION = Randomization(enabled=False)


def nominal_for(task: str) -> Randomization:
    """The default variation per task, sized so nominal episodes (almost) never fall.

    Measured: with 1 m/s pushes, friction down to 0.5 or a one-step action delay, 20 s nominal
    episodes fell (walking 1/20, dancing 3/20: every dance fall had the delay), so the defaults
    are narrower than training.
    """
    if task == "dance":
        return Randomization(friction=(0.6, 1.25), push_mps=0.2, action_delay_p=0.0)
    return Randomization(friction=(0.6, 1.25), push_mps=0.3)


def shifted_domain(task: str) -> Randomization:
    """A deliberately different "deployment" domain for the sim-to-real benchmark (Protocol B).

    Against :func:`nominal_for`: lower floor friction, heavier links and torso, softer PD gains,
    one extra control step of action latency in every walking episode (dancing falls with any
    delay, see :func:`nominal_for`) and twice the sensor noise. Each
    change stays inside what the policies tolerate (the robot keeps walking), so nominal runs in
    this domain are nominal behaviour a monitor calibrated in simulation has never seen.
    """
    base = nominal_for(task)
    return Randomization(
        friction=(0.5, 0.7),
        gain_scale=(0.85, 1.0),
        link_mass_scale=(1.05, 1.2),
        base_mass_kg=(1.0, 4.0),
        com_offset_m=base.com_offset_m,
        action_delay_p=base.action_delay_p,
        extra_action_delay=1 if task == "velocity" else 0,
        push_mps=base.push_mps,
        push_interval_s=base.push_interval_s,
        noise_gyro=2 * base.noise_gyro,
        noise_q=2 * base.noise_q,
        noise_dq=2 * base.noise_dq,
    )


def sample_nominal(cfg: Randomization, rng: np.random.Generator, n_steps: int) -> dict[str, Any]:
    """Draw one episode's nominal variation (always the same number of draws)."""
    p = {
        "friction": float(rng.uniform(*cfg.friction)),
        "gain_scale": rng.uniform(*cfg.gain_scale, size=(2, 29)).tolist(),
        "link_mass_scale": rng.uniform(*cfg.link_mass_scale, size=len(_RANDOMIZED_LINKS)).tolist(),
        "base_mass_kg": float(rng.uniform(*cfg.base_mass_kg)),
        "com_offset_m": rng.uniform(-cfg.com_offset_m, cfg.com_offset_m, size=3).tolist(),
        "action_delay": int(rng.uniform() < cfg.action_delay_p) + int(cfg.extra_action_delay),
    }
    pushes, t = [], rng.uniform(*cfg.push_interval_s)
    while t < n_steps * CONTROL_DT:
        v = rng.uniform(0, cfg.push_mps)
        a = rng.uniform(-np.pi, np.pi)
        pushes.append([int(t / CONTROL_DT), float(v * np.cos(a)), float(v * np.sin(a))])
        t += rng.uniform(*cfg.push_interval_s)
    p["pushes"] = pushes
    return p if cfg.enabled else {}


def apply_nominal(sim, p: dict[str, Any]) -> None:
    """Write the sampled variation into the episode's model and gains.

    The floor friction reaches the feet of both robot models: holosoma's through its foot-floor
    contact pairs (``pair_friction``), mjlab's through the floor geom (its feet carry none).
    """
    if not p:
        return
    import mujoco

    m, g1 = sim.model, sim.g1
    m.pair_friction[:, 0:2] = p["friction"]
    m.geom_friction[g1.floor, 0] = p["friction"]
    sim.kp *= np.asarray(p["gain_scale"][0])
    sim.kd *= np.asarray(p["gain_scale"][1])
    for name, f in zip(_RANDOMIZED_LINKS, p["link_mass_scale"], strict=True):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        m.body_mass[b] *= f
        m.body_inertia[b] *= f
    t = g1.torso
    m.body_mass[t] += p["base_mass_kg"]
    m.body_ipos[t] += np.asarray(p["com_offset_m"])


def sensor_noise(cfg: Randomization, rng: np.random.Generator) -> np.ndarray | None:
    """(61,) noise for gyro (3), q (29), dq (29), drawn every step; None when disabled."""
    u = rng.uniform(-1.0, 1.0, 61)
    if not cfg.enabled:
        return None
    u[:3] *= cfg.noise_gyro
    u[3:32] *= cfg.noise_q
    u[32:] *= cfg.noise_dq
    return u
