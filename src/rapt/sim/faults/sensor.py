"""Observation faults. They corrupt the reading the POLICY receives, so the closed loop reacts;
the monitor observation is built from the same corrupted reading (it is what the robot reports),
while ``obs_clean`` keeps the truth."""

from __future__ import annotations

from collections import deque

import numpy as np

from rapt.sim._math import quat_from_axis_angle, quat_mul, quat_to_mat
from rapt.sim.faults.base import Fault, lerp
from rapt.sim.scene import CONTROL_DT, DEFAULT_POSE, JOINTS
from rapt.sim.sensors import Reading


def _some_joints(rng, lo=1, hi=4) -> list[str]:
    n = int(rng.integers(lo, hi + 1))
    return [JOINTS[j] for j in sorted(rng.choice(len(JOINTS), size=n, replace=False))]


def _idx(names) -> list[int]:
    return [JOINTS.index(j) for j in names]


class ObsLatency(Fault):
    """The whole reading arrives k control steps late (a stalled state-estimation thread)."""

    name = "obs_latency"
    kind = "observation"
    ranges = "delay 1-8 control steps (20-160 ms)"

    @classmethod
    def sample_params(cls, s, rng):
        return {"steps": int(round(lerp(1, 8, s)))}

    def bind(self, sim):
        super().bind(sim)
        self._buf = deque(maxlen=self.params["steps"] + 1)

    def sense(self, r, t):
        self._buf.append(r.copy())
        return self._buf[0].copy() if t >= self.onset else r


class SensorNoise(Fault):
    """Extra white noise on every proprioceptive channel (EMI, a loose connector)."""

    name = "sensor_noise"
    kind = "observation"
    ranges = "Gaussian sigma: gyro 0.05-0.6 rad/s, IMU tilt 0.005-0.06 rad, q 0.005-0.08 rad, " \
             "dq 0.1-2.0 rad/s"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        return {
            "gyro": lerp(0.05, 0.6, s),
            "tilt": lerp(0.005, 0.06, s),
            "q": lerp(0.005, 0.08, s),
            "dq": lerp(0.1, 2.0, s),
        }

    def sense(self, r, t):
        if t < self.onset:
            return r
        p, rng = self.params, self.sim.fault_rng
        out = r.copy()
        out.gyro += rng.normal(0, p["gyro"], 3)
        tilt = rng.normal(0, p["tilt"], 3)
        angle = np.linalg.norm(tilt)
        if angle > 0:
            out.quat = quat_mul(r.quat, quat_from_axis_angle(tilt, angle))
        out.q += rng.normal(0, p["q"], 29)
        out.dq += rng.normal(0, p["dq"], 29)
        return out


class SensorBias(Fault):
    """A constant offset or a slow drift on the gyro or on 1-4 joint encoders."""

    name = "sensor_bias"
    kind = "observation"
    ranges = "gyro: bias 0.05-0.6 rad/s or drift 0.02-0.3 rad/s per s; joints (1-4): bias " \
             "0.02-0.25 rad or drift 0.01-0.12 rad/s"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        mode = ("bias", "drift")[int(rng.integers(2))]
        target = ("gyro", "joints")[int(rng.integers(2))]
        table = {("bias", "gyro"): (0.05, 0.6), ("drift", "gyro"): (0.02, 0.3),
                 ("bias", "joints"): (0.02, 0.25), ("drift", "joints"): (0.01, 0.12)}  # fmt: skip
        size = lerp(*table[(mode, target)], s)
        n = 3 if target == "gyro" else int(rng.integers(1, 5))
        signs = rng.choice([-1.0, 1.0], size=n).tolist()
        joints = [JOINTS[j] for j in sorted(rng.choice(29, size=n, replace=False))]
        return {"mode": mode, "target": target, "size": size, "signs": signs,
                "joints": joints if target == "joints" else []}  # fmt: skip

    def sense(self, r, t):
        if t < self.onset:
            return r
        p = self.params
        k = 1.0 if p["mode"] == "bias" else (t - self.onset + 1) * CONTROL_DT
        offset = k * p["size"] * np.asarray(p["signs"])
        out = r.copy()
        if p["target"] == "gyro":
            out.gyro += offset
        else:
            out.q[_idx(p["joints"])] += offset
        return out


class FrozenSensor(Fault):
    """A sensor keeps reporting its last value: the IMU, or 1-4 joint encoders."""

    name = "frozen_sensor"
    kind = "observation"
    ranges = "IMU (orientation + gyro) with probability 0.3, else 1-4 joints (1 + 3 s)"

    @classmethod
    def sample_params(cls, s, rng):
        if rng.uniform() < 0.3:
            return {"target": "imu", "joints": []}
        joints = rng.choice(29, size=1 + int(round(3 * s)), replace=False)
        return {"target": "joints", "joints": [JOINTS[j] for j in sorted(joints)]}

    def bind(self, sim):
        super().bind(sim)
        self._last = None
        self._held = None

    def sense(self, r, t):
        if t < self.onset:
            self._last = r.copy()
            return r
        if self._held is None:
            self._held = self._last if self._last is not None else r.copy()
        out = r.copy()
        if self.params["target"] == "imu":
            out.quat, out.gyro = self._held.quat.copy(), self._held.gyro.copy()
        else:
            idx = _idx(self.params["joints"])
            out.q[idx], out.dq[idx] = self._held.q[idx], self._held.dq[idx]
        return out


class ObsScaling(Fault):
    """A channel reports a scaled value (wrong unit, gear ratio or calibration constant)."""

    name = "obs_scaling"
    kind = "observation"
    ranges = "factor x0.8 down to x0.3 or x1.25 up to x3 on: gyro, all joint velocities, or " \
             "1-4 joint positions (about the default pose)"  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        factor = lerp(0.8, 0.3, s) if rng.uniform() < 0.5 else lerp(1.25, 3.0, s)
        target = ("gyro", "dq", "q")[int(rng.integers(3))]
        joints = _some_joints(rng) if target == "q" else []
        return {"factor": factor, "target": target, "joints": joints}

    def sense(self, r, t):
        if t < self.onset:
            return r
        p, out = self.params, r.copy()
        if p["target"] == "gyro":
            out.gyro *= p["factor"]
        elif p["target"] == "dq":
            out.dq *= p["factor"]
        else:
            i = _idx(p["joints"])
            out.q[i] = DEFAULT_POSE[i] + p["factor"] * (r.q[i] - DEFAULT_POSE[i])
        return out


class ObsSwap(Fault):
    """Two joints' readings are swapped (left/right wiring or an index error in the driver)."""

    name = "obs_swap"
    kind = "observation"
    ranges = "one left/right joint pair; s picks the joint: arm (low) to hip/knee (high)"

    _BY_RISK = ("wrist_yaw", "wrist_pitch", "wrist_roll", "elbow", "shoulder_yaw", "shoulder_roll",
                "shoulder_pitch", "ankle_roll", "hip_yaw", "ankle_pitch", "hip_roll", "knee",
                "hip_pitch")  # fmt: skip

    @classmethod
    def sample_params(cls, s, rng):
        k = min(int(s * len(cls._BY_RISK)), len(cls._BY_RISK) - 1)
        return {"joints": [f"left_{cls._BY_RISK[k]}", f"right_{cls._BY_RISK[k]}"]}

    def sense(self, r, t):
        if t < self.onset:
            return r
        a, b = _idx(self.params["joints"])
        out = r.copy()
        out.q[[a, b]], out.dq[[a, b]] = r.q[[b, a]], r.dq[[b, a]]
        return out


class ImuFrame(Fault):
    """The IMU is mounted (or configured) rotated: orientation and gyro in a wrong frame."""

    name = "imu_frame"
    kind = "observation"
    ranges = "rotation 2-25 deg about a random axis"

    @classmethod
    def sample_params(cls, s, rng):
        return {"angle_deg": lerp(2, 25, s), "axis": rng.normal(size=3).tolist()}

    def bind(self, sim):
        super().bind(sim)
        self._q = quat_from_axis_angle(np.asarray(self.params["axis"]),
                                       np.deg2rad(self.params["angle_deg"]))  # fmt: skip
        self._rt = quat_to_mat(self._q).T

    def sense(self, r, t):
        if t < self.onset:
            return r
        return Reading(quat_mul(r.quat, self._q), self._rt @ r.gyro, r.q.copy(), r.dq.copy())
