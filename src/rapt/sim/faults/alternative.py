"""Second implementations of the fault categories: the same root cause, other physics.

Each class here produces a fault of an existing category (``category``, one of
:data:`rapt.sim.faults.FAULTS`, so the same taxonomy cause) through a different mechanism or at a
different place in the loop: a swap in the policy's input instead of the sensor driver, gain loss
as a torque limit instead of a PD-gain drop, a payload on a hand instead of the torso, and so on.
They are registered apart from the 15 standard faults (``rapt.sim.faults.ALT_FAULTS``; ``--faults
alt``) and never change what the standard names do or sample. Their records carry ``category``
and ``implementation``. A diagnosis model may train on every other one
(:data:`rapt.diagnose.taxonomy.TRAINABLE_ALTERNATIVES`); the others
(:func:`rapt.diagnose.evaluate.is_held_out_implementation`) stay out of every training set: they
measure whether the diagnosis learned the cause or the ways the simulator happened to produce
it.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from rapt.sim._math import quat_from_axis_angle, quat_mul
from rapt.sim.faults.actuator import MotorFailure
from rapt.sim.faults.base import Fault, lerp
from rapt.sim.faults.physical import Push
from rapt.sim.faults.sensor import ObsLatency, ObsSwap, _idx, _some_joints
from rapt.sim.scene import CONTROL_DT, JOINTS, LEG_JOINTS
from rapt.sim.sensors import Reading


class AltFault(Fault):
    """A second implementation of the standard fault ``category``."""

    category: ClassVar[str] = ""
    implementation: ClassVar[str] = ""

    def record(self):
        return {**super().record(), "category": self.category,
                "implementation": self.implementation}  # fmt: skip


def _body(sim, name: str) -> int:
    import mujoco

    return int(mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, name))


class ObsSwapPolicy(AltFault):
    """Two joints are exchanged in the POLICY's input only (an index error in the policy's
    observation builder): the robot's reported state, which the monitor reads, stays right."""

    name = "obs_swap_policy"
    category = "obs_swap"
    implementation = "policy_input"
    kind = "observation"
    ranges = "one left/right joint pair exchanged in the policy input (monitor reading intact); " \
             "s picks the joint as for obs_swap"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        return ObsSwap.sample_params(s, rng)

    def bind(self, sim):
        super().bind(sim)
        pol, model, self._t = sim.policy, sim.model, -1
        original = type(pol).observe.__get__(pol)  # the class's method, never a stale wrapper
        a, b = _idx(self.params["joints"])

        def observe(r: Reading, last_action: np.ndarray) -> np.ndarray:
            if sim.model is not model:  # a later episode: this fault is over
                pol.__dict__.pop("observe", None)
                return original(r, last_action)
            if self._t >= self.onset:
                r = r.copy()
                r.q[[a, b]], r.dq[[a, b]] = r.q[[b, a]], r.dq[[b, a]]
            return original(r, last_action)

        pol.observe = observe

    def sense(self, r, t):
        self._t = t  # the step the next policy input belongs to; the reading itself is intact
        return r


class GainTorqueLimit(AltFault):
    """1-6 leg drives can no longer deliver their rated torque (current limit of an overheated
    or browned-out driver): the PD law is unchanged, its output is clipped."""

    name = "gain_torque_limit"
    category = "gain"
    implementation = "torque_limit"
    kind = "actuator"
    ranges = "torque limit x0.2 down to x0.02 of the rated effort on 1-6 random leg joints " \
             "(kp, kd unchanged)"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        n = int(rng.integers(1, 7))
        joints = sorted(rng.choice(LEG_JOINTS, size=n, replace=False).tolist())
        return {"limit_fraction": lerp(0.2, 0.02, s), "joints": [JOINTS[j] for j in joints]}

    def bind(self, sim):
        super().bind(sim)
        self._i = _idx(self.params["joints"])
        self._lim = self.params["limit_fraction"] * sim.g1.effort[self._i]

    def torque(self, tau, t):
        if t >= self.onset:
            tau[self._i] = np.clip(tau[self._i], -self._lim, self._lim)
        return tau


class PayloadArm(AltFault):
    """A load hangs from one hand at onset (a carried object): mass added at the wrist link's
    centre of mass, the torso unchanged."""

    name = "payload_arm"
    category = "payload"
    implementation = "arm"
    kind = "physics"
    ranges = "+1 to +8 kg on the left or right wrist_yaw_link (the hand)"

    @classmethod
    def sample_params(cls, s, rng):
        return {"mass_kg": lerp(1, 8, s), "body": f"{rng.choice(['left', 'right'])}_wrist_yaw_link"}

    def begin(self, t):
        if t == self.onset:
            b = _body(self.sim, self.params["body"])
            self.sim.model.body_mass[b] += self.params["mass_kg"]  # a point mass at the body's CoM


def _foot_pairs(model, side: str) -> list[int]:
    import mujoco

    out = []
    for i in range(model.npair):
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
                 for g in (model.pair_geom1[i], model.pair_geom2[i])]  # fmt: skip
        if any(n.startswith(f"{side}_foot") for n in names):
            out.append(i)
    return out


class FrictionSole(AltFault):
    """One foot's sole turns slippery at onset (a worn or contaminated sole): the floor and the
    other foot keep their friction."""

    name = "friction_sole"
    category = "friction"
    implementation = "foot_sole"
    kind = "physics"
    ranges = "friction coefficient 0.45 down to 0.05 on the left or right foot only"

    @classmethod
    def sample_params(cls, s, rng):
        return {"mu": lerp(0.45, 0.05, s), "foot": str(rng.choice(["left", "right"]))}

    def begin(self, t):
        if t != self.onset:
            return
        import mujoco

        m, mu, side = self.sim.model, self.params["mu"], self.params["foot"]
        pairs = _foot_pairs(m, side)
        if pairs:  # holosoma: explicit foot-floor pairs carry the friction
            m.pair_friction[pairs, 0:2] = mu
            return
        # dynamic contacts (mjlab): MuJoCo takes the larger geom friction, so the floor drops to
        # mu and the other foot's geoms take the floor's old value
        floor = self.sim.g1.floor
        other = "right" if side == "left" else "left"
        for g in range(m.ngeom):
            if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith(f"{other}_foot"):
                m.geom_friction[g, 0] = m.geom_friction[floor, 0]
        m.geom_friction[floor, 0] = mu


class SensorBiasImu(AltFault):
    """The IMU's orientation estimate is offset or drifts (an attitude filter with a biased
    accelerometer); the gyro stays right, unlike a rotated IMU (``imu_frame``)."""

    name = "sensor_bias_imu"
    category = "sensor_bias"
    implementation = "imu_orientation"
    kind = "observation"
    ranges = "orientation only, about a random horizontal axis: offset 1-12 deg or drift " \
             "0.2-3 deg/s"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        mode = ("bias", "drift")[int(rng.integers(2))]
        size = lerp(1, 12, s) if mode == "bias" else lerp(0.2, 3.0, s)
        a = float(rng.uniform(-np.pi, np.pi))
        return {"mode": mode, "size_deg": size, "axis": [float(np.cos(a)), float(np.sin(a)), 0.0]}

    def angle_deg(self, t: int) -> float:
        p = self.params
        return p["size_deg"] * (1.0 if p["mode"] == "bias" else (t - self.onset + 1) * CONTROL_DT)

    def sense(self, r, t):
        if t < self.onset:
            return r
        out = r.copy()
        rot = quat_from_axis_angle(np.asarray(self.params["axis"]), np.deg2rad(self.angle_deg(t)))
        out.quat = quat_mul(r.quat, rot)
        return out


class MotorLocked(AltFault):
    """One joint seizes at onset (a jammed gearbox or an engaged brake): it holds the angle it
    had, whatever its drive commands (a two-sided joint limit at that angle)."""

    name = "motor_locked"
    category = "motor_failure"
    implementation = "locked_joint"
    kind = "actuator"
    ranges = "one joint locked at its onset angle; s picks the group as for motor_failure"

    @classmethod
    def sample_params(cls, s, rng):
        return MotorFailure.sample_params(s, rng)

    def begin(self, t):
        if t != self.onset:
            return
        import mujoco

        m, d = self.sim.model, self.sim.data
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{self.params['joint']}_joint")
        q = float(d.qpos[m.jnt_qposadr[j]])
        m.jnt_limited[j] = 1
        m.jnt_range[j] = (q - 1e-4, q + 1e-4)
        m.jnt_margin[j] = 0.0
        # a stiff limit (10 ms time constant, hard impedance): under full drive torque the joint
        # gives about 0.3-0.4 deg, the compliance of a gear train, instead of the default 1 deg
        m.jnt_solref[j] = (0.01, 1.0)
        m.jnt_solimp[j, :3] = (0.99, 0.999, 0.001)


class PushArm(AltFault, Push):
    """A horizontal force on one hand for a short time (the hand hits a door frame or is pulled)."""

    name = "push_arm"
    category = "push"
    implementation = "hand"
    kind = "physics"
    ranges = "force 20-200 N, duration 0.1-0.25 s, random horizontal direction, on one " \
             "wrist_yaw_link"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        return {
            "force_n": lerp(20, 200, s),
            "duration_s": float(rng.uniform(0.1, 0.25)),
            "direction_rad": float(rng.uniform(-np.pi, np.pi)),
            "body": f"{rng.choice(['left', 'right'])}_wrist_yaw_link",
        }

    def bind(self, sim):
        super().bind(sim)
        self._b = _body(sim, self.params["body"])

    def _target(self) -> int:
        return self._b


class ActionJitter(AltFault):
    """The actions reach the motors with a delay that changes every step (a bus shared with
    other traffic); the drives keep the newest command that has arrived."""

    name = "action_latency_jitter"
    category = "action_latency"
    implementation = "jitter"
    kind = "action"
    ranges = "per-step delay uniform in 0..k control steps, k = 1-6 (up to 120 ms)"

    @classmethod
    def sample_params(cls, s, rng):
        return {"max_steps": int(round(lerp(1, 6, s)))}

    def bind(self, sim):
        super().bind(sim)
        self._sent: list[tuple[int, int, np.ndarray]] = []
        self._applied = (-1, None)

    def command(self, action, t):
        if t < self.onset:
            self._applied = (t, action)
            return action
        delay = int(self.sim.fault_rng.integers(0, self.params["max_steps"] + 1))
        self._sent.append((t + delay, t, action.copy()))
        arrived = [s for s in self._sent if s[0] <= t]
        self._sent = [s for s in self._sent if s[0] > t]
        for _, sent_at, a in arrived:
            if sent_at > self._applied[0]:
                self._applied = (sent_at, a)
        return self._applied[1]


class ObsLatencyJoints(AltFault, ObsLatency):
    """Only the joint encoders arrive k control steps late (a slow encoder bus); the IMU is on
    time."""

    name = "obs_latency_joints"
    category = "obs_latency"
    implementation = "joint_encoders"
    kind = "observation"
    ranges = "joint positions and velocities delayed 1-8 control steps (IMU on time)"

    def sense(self, r, t):  # the delay and its buffer as in ObsLatency
        self._buf.append((r.q.copy(), r.dq.copy()))
        if t < self.onset:
            return r
        out = r.copy()
        out.q, out.dq = self._buf[0][0].copy(), self._buf[0][1].copy()
        return out


class SensorNoiseSpikes(AltFault):
    """Impulsive noise: isolated large spikes on random channels (electrical interference from
    the motors), instead of a raised white-noise floor."""

    name = "sensor_noise_spikes"
    category = "sensor_noise"
    implementation = "spikes"
    kind = "observation"
    ranges = "each channel each step with probability 0.01-0.1: a spike of gyro 0.5 rad/s, " \
             "q 0.1 rad, dq 3 rad/s (x N(0, 1))"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        return {"p": lerp(0.01, 0.1, s), "gyro": 0.5, "q": 0.1, "dq": 3.0}

    def sense(self, r, t):
        if t < self.onset:
            return r
        p, rng, out = self.params, self.sim.fault_rng, r.copy()
        for field, n in (("gyro", 3), ("q", 29), ("dq", 29)):
            hit = rng.uniform(size=n) < p["p"]
            getattr(out, field)[hit] += p[field] * rng.normal(size=int(hit.sum()))
        return out


class MotorDeadband(AltFault):
    """The leg drives ignore small torque commands and lose that much of large ones (gear
    backlash or a driver's dead band), instead of a lag, damping or friction."""

    name = "motor_deadband"
    category = "motor_dynamics"
    implementation = "deadband"
    kind = "actuator"
    ranges = "torque dead band 1-15 N m on all leg joints"

    @classmethod
    def sample_params(cls, s, rng):
        return {"band_nm": lerp(1, 15, s)}

    def torque(self, tau, t):
        if t >= self.onset:
            legs = tau[: len(LEG_JOINTS)]
            band = self.params["band_nm"]
            tau[: len(LEG_JOINTS)] = np.sign(legs) * np.maximum(np.abs(legs) - band, 0.0)
        return tau


class FrozenSensorZero(AltFault):
    """1-4 joint encoders go dead and report zero position and velocity (a lost encoder supply),
    instead of holding their last value."""

    name = "frozen_sensor_zero"
    category = "frozen_sensor"
    implementation = "dead_zero"
    kind = "observation"
    ranges = "1-4 joints read q = 0 rad (absolute), dq = 0"

    @classmethod
    def sample_params(cls, s, rng):
        return {"joints": _some_joints(rng, 1, 1 + int(round(3 * s)))}

    def sense(self, r, t):
        if t < self.onset:
            return r
        out, i = r.copy(), _idx(self.params["joints"])
        out.q[i], out.dq[i] = 0.0, 0.0
        return out


class InitStateArms(AltFault):
    """The episode starts with the arms and waist away from their nominal pose (a previous task
    left them there), instead of a tilted, moving base."""

    name = "init_state_arms"
    category = "init_state"
    implementation = "arms_waist"
    kind = "init"
    ranges = "waist and arm joint offsets, each uniform in +-(0.1-1.0) rad; base and legs nominal"

    @classmethod
    def sample_params(cls, s, rng):
        return {"joint_offsets_rad": (lerp(0.1, 1.0, s) * rng.uniform(-1, 1, 17)).tolist()}

    def init_state(self, qpos, qvel):
        m = self.sim.model
        adr = self.sim.g1.qpos_adr[12:]
        jids = [int(np.flatnonzero(m.jnt_qposadr == a)[0]) for a in adr]
        q = qpos[adr] + np.asarray(self.params["joint_offsets_rad"])
        lo, hi = m.jnt_range[jids, 0], m.jnt_range[jids, 1]
        qpos[adr] = np.where(m.jnt_limited[jids].astype(bool), np.clip(q, lo, hi), q)


ALT_FAULT_TYPES: dict[str, type[AltFault]] = {
    c.name: c
    for c in (
        PushArm, PayloadArm, FrictionSole, GainTorqueLimit, MotorLocked, MotorDeadband,
        ActionJitter, ObsLatencyJoints, SensorNoiseSpikes, SensorBiasImu, FrozenSensorZero,
        ObsSwapPolicy, InitStateArms,
    )
}  # fmt: skip
