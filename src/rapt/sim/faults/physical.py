"""Faults of the world and the body: push, payload, ground friction, initial-state perturbation."""

from __future__ import annotations

import numpy as np

from rapt.sim._math import quat_from_axis_angle, quat_mul
from rapt.sim.faults.base import Fault, lerp
from rapt.sim.scene import CONTROL_DT


class Push(Fault):
    """A horizontal force on the torso for a short time (a shove or a collision)."""

    name = "push"
    kind = "physics"
    ranges = "force 20-400 N, duration 0.1-0.25 s, random horizontal direction, on torso_link"

    @classmethod
    def sample_params(cls, s, rng):
        return {
            "force_n": lerp(20, 400, s),
            "duration_s": float(rng.uniform(0.1, 0.25)),
            "direction_rad": float(rng.uniform(-np.pi, np.pi)),
        }

    def _steps(self) -> int:
        return max(1, round(self.params["duration_s"] / CONTROL_DT))

    def active(self, t):
        return self.onset <= t < self.onset + self._steps()

    def _target(self) -> int:
        """The body the force acts on."""
        return self.sim.g1.torso

    def wrench(self, t):
        if not self.active(t):
            return None
        f, a = self.params["force_n"], self.params["direction_rad"]
        return self._target(), np.array([f * np.cos(a), f * np.sin(a), 0, 0, 0, 0])


class Payload(Fault):
    """Extra mass attached to the torso at onset (a carried load)."""

    name = "payload"
    kind = "physics"
    ranges = "+3 to +25 kg on torso_link"

    @classmethod
    def sample_params(cls, s, rng):
        return {"mass_kg": lerp(3, 25, s)}

    def begin(self, t):
        if t == self.onset:
            m, b = self.sim.model, self.sim.g1.torso
            ratio = (m.body_mass[b] + self.params["mass_kg"]) / m.body_mass[b]
            m.body_mass[b] *= ratio
            m.body_inertia[b] *= ratio


class Friction(Fault):
    """The floor turns slippery at onset (wet or icy ground)."""

    name = "friction"
    kind = "physics"
    ranges = "friction coefficient 0.45 down to 0.05 (nominal 0.6-1.25)"

    @classmethod
    def sample_params(cls, s, rng):
        return {"mu": lerp(0.45, 0.05, s)}

    def begin(self, t):
        if t == self.onset:
            m = self.sim.model
            m.pair_friction[:, 0:2] = self.params["mu"]
            m.geom_friction[self.sim.g1.floor, 0] = self.params["mu"]


class InitState(Fault):
    """The episode starts away from the nominal initial state (tilted, moving, odd joints)."""

    name = "init_state"
    kind = "init"
    ranges = "base tilt 2-30 deg, base velocity 0.1-2.0 m/s, leg joint offsets 0.02-0.4 rad"

    @classmethod
    def sample_params(cls, s, rng):
        axis = rng.normal(size=2)
        vdir = rng.uniform(-np.pi, np.pi)
        return {
            "tilt_deg": lerp(2, 30, s),
            "tilt_axis": [float(axis[0]), float(axis[1])],
            "velocity_mps": lerp(0.1, 2.0, s),
            "velocity_dir_rad": float(vdir),
            "joint_offsets_rad": (lerp(0.02, 0.4, s) * rng.uniform(-1, 1, 12)).tolist(),
        }

    def init_state(self, qpos, qvel):
        p = self.params
        axis = np.array([*p["tilt_axis"], 0.0])
        tilt = quat_from_axis_angle(axis, np.deg2rad(p["tilt_deg"]))
        qpos[3:7] = quat_mul(tilt, qpos[3:7])
        qvel[0:2] += p["velocity_mps"] * np.array([np.cos(p["velocity_dir_rad"]),
                                                   np.sin(p["velocity_dir_rad"])])  # fmt: skip
        qpos[self.sim.g1.qpos_adr[:12]] += np.asarray(p["joint_offsets_rad"])
