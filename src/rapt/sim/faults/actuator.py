"""Faults of the drive train: gains, a dead motor, motor dynamics, action latency."""

from __future__ import annotations

from collections import deque

from rapt.sim.faults.base import Fault, lerp
from rapt.sim.scene import JOINTS, LEG_JOINTS, PHYSICS_DT


class Gain(Fault):
    """PD gains (stiffness and damping) of 1-6 leg joints drop: a weak or overheated drive."""

    name = "gain"
    kind = "actuator"
    ranges = "kp, kd x 0.6 down to x 0.02 on 1-6 random leg joints"

    @classmethod
    def sample_params(cls, s, rng):
        n = int(rng.integers(1, 7))
        joints = sorted(rng.choice(LEG_JOINTS, size=n, replace=False).tolist())
        return {"factor": lerp(0.6, 0.02, s), "joints": [JOINTS[j] for j in joints]}

    def begin(self, t):
        if t == self.onset:
            idx = [JOINTS.index(j) for j in self.params["joints"]]
            self.sim.kp[idx] *= self.params["factor"]
            self.sim.kd[idx] *= self.params["factor"]


class MotorFailure(Fault):
    """One motor stops producing torque (broken driver, cut cable). Severity picks the joint
    group: legs are the most critical."""

    name = "motor_failure"
    kind = "actuator"
    ranges = "one joint, torque 0; s < 1/3 arm/wrist, 1/3-2/3 waist/ankle/hip yaw, > 2/3 knee/hip"

    _GROUPS = (
        [j for j in JOINTS if "shoulder" in j or "elbow" in j or "wrist" in j],
        [j for j in JOINTS if "waist" in j or "ankle" in j or "hip_yaw" in j],
        [j for j in JOINTS if "knee" in j or "hip_pitch" in j or "hip_roll" in j],
    )

    @classmethod
    def sample_params(cls, s, rng):
        group = cls._GROUPS[min(int(s * 3), 2)]
        return {"joint": group[int(rng.integers(len(group)))]}

    def bind(self, sim):
        super().bind(sim)
        self._j = JOINTS.index(self.params["joint"])

    def torque(self, tau, t):
        if t >= self.onset:
            tau[self._j] = 0.0
        return tau


class MotorDynamics(Fault):
    """The motors respond differently from the training model: a torque lag, extra viscous
    damping or extra dry friction in the leg joints."""

    name = "motor_dynamics"
    kind = "actuator"
    ranges = "one of: torque lag 10-80 ms (all joints); damping +0.5-6 N m s/rad or friction " \
             "+0.5-8 N m (leg joints)"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        mode = ("lag", "damping", "friction")[int(rng.integers(3))]
        value = {
            "lag": lerp(0.01, 0.08, s),
            "damping": lerp(0.5, 6, s),
            "friction": lerp(0.5, 8, s),
        }
        return {"mode": mode, "value": value[mode]}

    def bind(self, sim):
        super().bind(sim)
        self._lagged = None

    def begin(self, t):
        if t == self.onset and self.params["mode"] == "friction":
            dofs = self.sim.g1.dof_adr[list(LEG_JOINTS)]
            self.sim.model.dof_frictionloss[dofs] += self.params["value"]

    def torque(self, tau, t):
        if t < self.onset:
            return tau
        mode, v = self.params["mode"], self.params["value"]
        if mode == "lag":
            if self._lagged is None:
                self._lagged = tau.copy()
            self._lagged += PHYSICS_DT / (v + PHYSICS_DT) * (tau - self._lagged)
            return self._lagged.copy()
        if mode == "damping":
            dq = self.sim.data.qvel[self.sim.g1.dof_adr]
            tau[: len(LEG_JOINTS)] -= v * dq[: len(LEG_JOINTS)]
        return tau


class ActionLatency(Fault):
    """The actions reach the motors k control steps late (a congested bus or a slow process)."""

    name = "action_latency"
    kind = "action"
    ranges = "delay 1-6 control steps (20-120 ms)"

    @classmethod
    def sample_params(cls, s, rng):
        return {"steps": int(round(lerp(1, 6, s)))}

    def bind(self, sim):
        super().bind(sim)
        self._buf = deque(maxlen=self.params["steps"] + 1)

    def command(self, action, t):
        self._buf.append(action.copy())
        if t < self.onset:
            return action
        return self._buf[0]
