"""A pelvis orientation and angular rate from the legs' kinematics, fused with the gyro.

On flat ground the stance foot is flat, so the gravity direction in the pelvis frame is the stance
foot's vertical axis seen from the pelvis: ``g = -R_pelvis_foot[:, 2]``, with ``R_pelvis_foot`` from
the leg's forward kinematics of the joint encoders. A foot that does not move in the world also
fixes the pelvis' angular rate: ``w_pelvis = -J_rot(q) dq``, the foot's angular velocity relative
to the pelvis (base held fixed), negated. Both come from the encoders and the robot's description
alone, so they stay right when the IMU is rotated, frozen or biased. This is analytical redundancy
for the IMU channels of a monitor observation (``gyro`` and ``gravity`` roles).

:class:`OrientationEstimator` runs a small complementary filter at the control rate::

    predict   g <- normalise(g - dt * (w x g)),   w = gyro - bias   (or the kinematic rate)
    correct   g <- normalise((1 - k) g + k g_kin)                   (the stance foot's tilt)
    bias      b <- b + k_b * (gyro - w_kin - b)                      (rate innovation, gated)

and returns the projected gravity (3,) and a gyro estimate (3,) in the pelvis frame. With
``trust_imu=True`` (the IMU is believed) the gyro estimate is the bias-corrected gyro; with
``trust_imu=False`` (the monitor or the physical checks named the IMU) the gyro is not read at all:
the rate is the kinematic one and the gravity the kinematic tilt, propagated with it.

Contact: the stance foot is the lower one along the current gravity estimate, its depth
extrapolated ``lookahead_s`` ahead with its velocity relative to the pelvis (a foot that lifts
rises at once, a landing foot is still above the ground), with a small hysteresis.

Why MuJoCo kinematics and not pinocchio: MuJoCo is already the simulator's dependency (the ``sim``
extra) and reads the MJCF the policies were trained on, ``mj_kinematics`` + ``mj_comPos`` +
``mj_jacBody`` give the feet's poses and Jacobians in about 15 us, and a single model serves the
simulator and the estimate, so the two cannot disagree about the robot. Pinocchio (``pin``) would
add a heavy compiled dependency (and the URDF's frames beside the MJCF's) for the same numbers.
The estimate is numpy + mujoco only: it never imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rapt._deps import require
from rapt.channels import ChannelSchema
from rapt.errors import ConfigError


@dataclass(frozen=True)
class OrientationConfig:
    """Gains and gates of :class:`OrientationEstimator` (times in seconds)."""

    tilt_tau_s: float = 0.25
    """Time constant of the correction towards the kinematic tilt while the IMU is trusted."""
    tilt_tau_kin_s: float = 0.06
    """The same when the IMU is not trusted (named faulty: its rate may be rotated or biased, or
    frozen and replaced by the noisier kinematic rate)."""
    rate_tau_s: float = 0.02
    """Low-pass time constant of the kinematic rate when it replaces the gyro (the encoders'
    velocity noise passes through the leg's Jacobian; 0: unfiltered)."""
    bias_tau_s: float = 2.0
    """Time constant of the gyro-bias estimate (gyro minus kinematic rate, low-passed)."""
    bias_tau_named_s: float = 0.5
    """The same once the IMU is named faulty (a bias that appeared is learned quickly)."""
    bias_tau_gyro_fault_s: float = 0.2
    """... and faster still when the named IMU's gravity reading was judged right (the fault is
    the gyro's: a bias or a drift); a rotated IMU's gyro has no offset to learn, and learning it
    this fast only adds noise."""
    bias_gate_gyro_fault: float = 0.6
    """The innovation clip (rad/s) in that case."""
    bias_gate: float = 0.3
    """Rate innovations (gyro minus kinematic rate minus bias) are clipped to this norm (rad/s)
    before they enter the bias estimate: a stance change or a slipping foot moves it little, a
    new bias is still learned."""
    frozen_steps: int = 2
    gravity_agree_deg: float = 2.5
    """With the IMU named, its gravity reading is passed through when it agrees with the
    kinematic tilt within this on average (nominal walking: about 0.5 deg) and is not frozen: a
    gyro fault leaves it right, and it is less noisy than the estimate ..."""
    gravity_decide_s: float = 0.1
    """... judged over this long after the IMU is named (the estimate is used meanwhile)."""
    """A gyro reading unchanged (bit for bit) this many steps in a row is frozen."""
    max_bias: float = 1.0
    """The bias estimate is kept within +-this (rad/s)."""
    depth_scale_m: float = 0.01
    """Stance cost: a foot this much higher (along gravity) than the other costs 1."""
    lookahead_s: float = 0.08
    """Stance cost: a foot moving along gravity (lifting, landing) costs its speed times this,
    over ``depth_scale_m``."""
    rate_scale: float = 0.5
    """Stance cost: a foot whose kinematic rate differs this much (rad/s) from the best rate known
    costs 1 (a foot that turns in the world is not flat on the ground)."""
    hysteresis: float = 0.0
    """The other foot must cost this much less to become the stance foot."""
    gravity_std: float = 0.01
    """Typical error of a gravity axis (unit vector) against the reading on nominal walking (the
    G1: rms 0.0065 on x and y with the IMU ignored; a floor for z, whose error is second order)."""
    gyro_std: float = 0.25
    """Typical error of a gyro axis (rad/s) against the reading on nominal walking with the IMU
    ignored (the G1: rms 0.16-0.24; stance changes give rare spikes of about 1 rad/s)."""

    def __post_init__(self) -> None:
        for name in ("tilt_tau_s", "tilt_tau_kin_s", "bias_tau_s", "bias_gate", "max_bias"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"OrientationConfig.{name}={v!r} must be a finite number > 0")
        for name in ("depth_scale_m", "rate_scale", "gravity_std", "gyro_std", "bias_tau_named_s",
                     "bias_tau_gyro_fault_s", "bias_gate_gyro_fault",
                     "gravity_agree_deg", "gravity_decide_s"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"OrientationConfig.{name}={v!r} must be a finite number > 0")
        if not (isinstance(self.frozen_steps, int) and self.frozen_steps >= 1):
            raise ConfigError(f"OrientationConfig.frozen_steps={self.frozen_steps!r} must be an int >= 1")
        for name in ("lookahead_s", "hysteresis", "rate_tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"OrientationConfig.{name}={v!r} must be a finite number >= 0")


G1_FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
"""The G1's foot bodies (their frames are parallel to the pelvis at the zero pose)."""


class _Unchanged:
    """How many consecutive steps a reading has repeated exactly (a frozen sensor)."""

    def __init__(self, n: int) -> None:
        self.count = 0
        self._last = np.full(n, np.nan)

    def update(self, value: np.ndarray) -> int:
        if np.array_equal(value, self._last):
            self.count += 1
        else:
            self.count = 0
            self._last[:] = value
        return self.count


class OrientationEstimator:
    """Projected gravity and angular rate of the base from the joint encoders and the gyro.

    Args:
        model: a ``mujoco.MjModel`` of the robot (a floating base first, then its joints), or the
            path of its MJCF.
        schema: the monitor observation's channels: the ``gyro`` and ``gravity`` axes (x, y, z)
            and the ``joint_pos``/``joint_vel`` channels, matched to the model's joints by name
            (``<joint>`` or ``<joint>_joint``). Joints the schema lacks stay at zero.
        offsets: per joint, the value added to its ``joint_pos`` channel to get the joint angle
            (the G1 observation reports ``q - q0``: pass the default pose). Default: none.
        feet: the two foot bodies (left, right); their frames must be level when the foot is flat.
        base: the floating-base body the IMU is on (the frame gravity and rate are reported in).
        dt: the control period (s).
        config: gains and gates.

    Use: ``est.reset()`` per episode, then per step ``gravity, gyro = est.step(obs, trust_imu)``
    with the raw (D,) observation (physical units). The returned arrays are reused buffers.
    """

    def __init__(self, model, schema: ChannelSchema, offsets: Mapping[str, float] | None = None,
                 feet: Sequence[str] = G1_FEET, base: str = "pelvis", dt: float = 0.02,
                 config: OrientationConfig | None = None) -> None:  # fmt: skip
        mj = self._mj = require("mujoco", extra="sim", purpose="the kinematic orientation estimate")
        if isinstance(model, (str, Path)):
            model = mj.MjModel.from_xml_path(str(model))
        self.model, self.config, self.dt = model, config or OrientationConfig(), float(dt)
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"dt={dt!r} must be a finite number > 0")
        if model.nq < 7 or model.jnt_type[0] != mj.mjtJoint.mjJNT_FREE:
            raise ConfigError("the model's first joint must be the floating base (a free joint)")
        obj = mj.mjtObj
        self.base = mj.mj_name2id(model, obj.mjOBJ_BODY, base)
        self.feet = [mj.mj_name2id(model, obj.mjOBJ_BODY, f) for f in feet]
        missing = [n for n, i in zip([base, *feet], [self.base, *self.feet]) if i < 0]
        if missing or len(self.feet) != 2:
            raise ConfigError(f"the model has no body {missing} (need a base and two feet)")
        names = schema.names
        self.gyro_idx = self._axes(schema, "gyro")
        self.grav_idx = self._axes(schema, "gravity")
        offsets = dict(offsets or {})
        q_obs, q_adr, v_obs, v_adr, off = [], [], [], [], []
        for j, c in enumerate(schema.channels):
            if c.role not in ("joint_pos", "joint_vel") or c.joint is None:
                continue
            jid = mj.mj_name2id(model, obj.mjOBJ_JOINT, c.joint)
            if jid < 0:
                jid = mj.mj_name2id(model, obj.mjOBJ_JOINT, f"{c.joint}_joint")
            if jid < 0:
                raise ConfigError(f"channel {names[j]}: the model has no joint {c.joint!r} "
                                  f"(or {c.joint}_joint)")  # fmt: skip
            if c.role == "joint_pos":
                q_obs.append(j), q_adr.append(model.jnt_qposadr[jid])
                off.append(float(offsets.get(c.joint, 0.0)))
            else:
                v_obs.append(j), v_adr.append(model.jnt_dofadr[jid])
        if not q_obs or not v_obs:
            raise ConfigError("the schema has no joint_pos/joint_vel channels to compute the "
                              "kinematics from")  # fmt: skip
        self.q_obs, self.q_adr = np.array(q_obs), np.array(q_adr)
        self.v_obs, self.v_adr = np.array(v_obs), np.array(v_adr)
        self.q_off = np.array(off)
        self.data = mj.MjData(model)
        self._jac2d = np.zeros((12, model.nv))  # jacp, jacr of the left foot, then the right
        self._jac = [self._jac2d[3 * k : 3 * k + 3] for k in range(4)]
        self._vel = np.zeros(12)
        self._q = np.zeros(len(q_obs))
        self._dq = np.zeros(model.nv)
        self.gravity = np.zeros(3)
        """(3,) the filter's projected gravity (unit vector, base frame) after the last step."""
        self._decide_steps = max(1, int(round(self.config.gravity_decide_s / self.dt)))
        self.gravity_out = np.zeros(3)
        """(3,) what :meth:`step` returns: :attr:`gravity`, or with the IMU named and its gravity
        reading consistent (:attr:`gravity_reading_ok`) that reading."""
        self.gyro = np.zeros(3)
        """(3,) the estimated angular rate (rad/s, base frame) after the last step."""
        self.reset()

    @staticmethod
    def _axes(schema: ChannelSchema, role: str) -> np.ndarray:
        idx = {c.axis: j for j, c in enumerate(schema.channels) if c.role == role}
        if set(idx) != {"x", "y", "z"}:
            raise ConfigError(f"the schema needs the {role} axes x, y and z; found {sorted(idx)}")
        return np.array([idx["x"], idx["y"], idx["z"]])

    def reset(self) -> None:
        """Start a new episode: upright, no bias, no stance foot yet."""
        self.gravity[:] = (0.0, 0.0, -1.0)
        self.gyro[:] = 0.0
        self.bias = np.zeros(3)
        """(3,) the gyro bias estimate (rad/s)."""
        self.stance = -1
        """Index of the stance foot (0 left, 1 right) at the last step; -1 before the first."""
        self.g_kin = np.array([0.0, 0.0, -1.0])
        """(3,) the stance foot's kinematic tilt at the last step."""
        self.w_kin = np.zeros(3)
        """(3,) the stance foot's kinematic rate at the last step."""
        self.steps = 0
        self.gravity_reading_ok = False
        """With the IMU named: its gravity reading agreed with the kinematic tilt and is not
        frozen, so it is passed through (a gyro-only fault); else the estimate replaces it."""
        self.gravity_disagreement_deg = 0.0
        """Mean angle (degrees) between the gravity reading and the kinematic tilt over the first
        steps after the IMU was named."""
        self._named_steps, self._disagree_sum = 0, 0.0
        self._grav_unchanged = _Unchanged(3)
        self._g_imu = np.array([0.0, 0.0, -1.0])
        self.gyro_frozen = False
        """The gyro reading has not changed for ``frozen_steps``: its rate is not used."""
        self._gyro_unchanged = _Unchanged(3)
        self.data.qpos[:] = 0.0
        self.data.qpos[3] = 1.0  # the base at the origin, level: positions are in its frame
        self.data.qvel[:] = 0.0

    def kinematics(self, obs: np.ndarray, rate: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The stance foot's tilt (gravity direction, (3,)) and rate ((3,), rad/s) for ``obs``,
        also left in :attr:`g_kin`, :attr:`w_kin` and :attr:`stance`.

        ``rate``: the best rate known now (the bias-corrected gyro, or the last estimate); the
        stance foot is the one that is low, still along gravity and turns the base at that rate.
        """
        mj, m, d, cfg = self._mj, self.model, self.data, self.config
        np.add(obs[self.q_obs], self.q_off, out=self._q)
        d.qpos[self.q_adr] = self._q
        self._dq[self.v_adr] = obs[self.v_obs]
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        jac = self._jac
        for i, f in enumerate(self.feet):
            mj.mj_jacBody(m, d, jac[2 * i], jac[2 * i + 1], f)
        # (4, 3): foot linear and angular velocity relative to the base, left then right
        vel = np.matmul(self._jac2d, self._dq, out=self._vel).reshape(4, 3)
        g = self.gravity
        depth = d.xpos[self.feet] @ g  # along gravity: larger is lower
        vz = vel[0::2] @ g
        dl, dr = float(depth[0]), float(depth[1])
        c0 = (abs(float(vz[0])) * cfg.lookahead_s + max(0.0, dr - dl)) / cfg.depth_scale_m
        c1 = (abs(float(vz[1])) * cfg.lookahead_s + max(0.0, dl - dr)) / cfg.depth_scale_m
        if rate is not None:  # the base rate each foot implies, if it were still: -w_rel
            e = vel[1::2] + rate
            n = np.sqrt((e * e).sum(1))
            c0 += float(n[0]) / cfg.rate_scale
            c1 += float(n[1]) / cfg.rate_scale
        s = self.stance
        if s < 0:
            s = int(c1 < c0)
        elif (c0, c1)[1 - s] < (c0, c1)[s] - cfg.hysteresis:
            s = 1 - s
        self.stance = s
        xmat = d.xmat[self.feet[s]]
        self.g_kin[:] = (-xmat[2], -xmat[5], -xmat[8])  # -(third column) of R_base_foot
        np.negative(vel[2 * s + 1], out=self.w_kin)
        return self.g_kin, self.w_kin

    def step(self, obs, trust_imu: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """One control step on the raw observation ``obs`` (D,). Returns (gravity, gyro), reused
        (3,) buffers.

        ``trust_imu=False`` (the IMU was named faulty): its gravity reading is never used (it is
        read only to start from while trusted), and its gyro only through the bias state, which
        then adapts faster (``bias_tau_named_s``), and not at all while it is frozen (unchanged
        for ``frozen_steps``): the rate is then the kinematic one. A rotated or biased IMU so
        still gives a low-noise rate, corrected, and a gravity direction from the kinematics; a
        frozen one gives the kinematics alone.
        """
        obs = np.asarray(obs)
        cfg, dt = self.config, self.dt
        gyro = obs[self.gyro_idx].astype(np.float64)
        self.gyro_frozen = self._gyro_unchanged.update(gyro) >= cfg.frozen_steps
        use_gyro = trust_imu or not self.gyro_frozen
        # the rate that helps pick the stance foot: the trusted gyro, else the last estimate when
        # it is the kinematic one (a named gyro may still carry a bias the state has not learned)
        if trust_imu:
            ref = gyro - self.bias
        elif self.gyro_frozen and self.steps:
            ref = self.gyro
        else:
            ref = None
        g_kin, w_kin = self.kinematics(obs, ref)
        self._check_gravity_reading(obs, g_kin, trust_imu)
        g = self.gravity
        if self.steps == 0:  # start from the IMU's gravity if trusted, else the kinematic tilt
            g[:] = g_kin
            if trust_imu:
                g_imu = obs[self.grav_idx].astype(np.float64)
                n = float(np.linalg.norm(g_imu))
                if n > 0.5:
                    g[:] = g_imu / n
                np.subtract(gyro, self.bias, out=self.gyro)
            else:
                self.gyro[:] = w_kin
            self.steps = 1
            self.gravity_out[:] = g
            return self.gravity_out, self.gyro
        if use_gyro:
            gx, gy, gz = gyro.tolist()
            bx, by, bz = self.bias.tolist()
            kx, ky, kz = w_kin.tolist()
            # rate innovation, clipped (a stance change, a slip: outliers move the bias little)
            rx, ry, rz = gx - kx - bx, gy - ky - by, gz - kz - bz
            n = math.sqrt(rx * rx + ry * ry + rz * rz)
            if trust_imu:
                gate, tau = cfg.bias_gate, cfg.bias_tau_s
            elif self.gravity_reading_ok:  # the gravity reading is right: a gyro fault
                gate, tau = cfg.bias_gate_gyro_fault, cfg.bias_tau_gyro_fault_s
            else:
                gate, tau = cfg.bias_gate, cfg.bias_tau_named_s
            c = 1.0 if n <= gate else gate / n
            kb = c * dt / tau
            lim = cfg.max_bias
            bx = min(lim, max(-lim, bx + kb * rx))
            by = min(lim, max(-lim, by + kb * ry))
            bz = min(lim, max(-lim, bz + kb * rz))
            self.bias[:] = (bx, by, bz)
            self.gyro[:] = (gx - bx, gy - by, gz - bz)
            k = dt / (cfg.tilt_tau_s if trust_imu else cfg.tilt_tau_kin_s)
        else:
            if cfg.rate_tau_s == 0:
                self.gyro[:] = w_kin
            else:
                a = dt / (dt + cfg.rate_tau_s)
                self.gyro += a * (w_kin - self.gyro)
            k = dt / cfg.tilt_tau_kin_s
        # predict, dg/dt = -w x g (gravity is fixed in the world, the base turns under it), then
        # correct towards the kinematic tilt; 3-vectors in plain floats (numpy calls cost more)
        wx, wy, wz = self.gyro.tolist()
        gx, gy, gz = g.tolist()
        hx, hy, hz = g_kin.tolist()
        k = min(k, 1.0)
        a, h = (1.0 - k), k
        gx, gy, gz = (a * (gx - dt * (wy * gz - wz * gy)) + h * hx,
                      a * (gy - dt * (wz * gx - wx * gz)) + h * hy,
                      a * (gz - dt * (wx * gy - wy * gx)) + h * hz)  # fmt: skip
        n = 1.0 / math.sqrt(gx * gx + gy * gy + gz * gz)
        g[:] = (gx * n, gy * n, gz * n)
        self.steps += 1
        if not trust_imu and self.gravity_reading_ok:  # a gyro-only fault: the reading is right
            self.gravity_out[:] = self._g_imu
        else:
            self.gravity_out[:] = g
        return self.gravity_out, self.gyro

    def _check_gravity_reading(self, obs: np.ndarray, g_kin: np.ndarray, trust_imu: bool) -> None:
        """Decide, over the first ``gravity_decide_s`` after the IMU is named, whether its gravity
        reading agrees with the kinematic tilt (mean angle within ``gravity_agree_deg``); the
        decision holds until the IMU is trusted again (a stumble later must not flip it), except
        that a reading that freezes is replaced from then on."""
        cfg = self.config
        r = obs[self.grav_idx].astype(np.float64)
        grav_same = self._grav_unchanged.update(r)
        n = math.sqrt(float(r @ r))
        if trust_imu:
            self._named_steps, self._disagree_sum = 0, 0.0
            self.gravity_reading_ok = False  # (not used while trusted)
            return
        self._named_steps += 1
        if n < 0.5 or grav_same >= cfg.frozen_steps:
            self.gravity_reading_ok = False
            self._named_steps = self._decide_steps + 1  # decided: replaced
            return
        self._g_imu[:] = r / n
        if self._named_steps <= self._decide_steps:
            c = min(1.0, max(-1.0, float(self._g_imu @ g_kin)))
            self._disagree_sum += math.degrees(math.acos(c))
            self.gravity_disagreement_deg = self._disagree_sum / self._named_steps
            self.gravity_reading_ok = (self._named_steps == self._decide_steps
                                       and self.gravity_disagreement_deg <= cfg.gravity_agree_deg)  # fmt: skip

    # ---- as a substitution source (rapt.monitor.substitute.ChannelEstimate)

    def provides(self) -> tuple[np.ndarray, np.ndarray]:
        """The channels it estimates (the gyro, then the gravity axes) and their typical error."""
        idx = np.concatenate([self.gyro_idx, self.grav_idx])
        sd = np.r_[np.full(3, self.config.gyro_std), np.full(3, self.config.gravity_std)]
        return idx, sd

    def update(self, obs: np.ndarray, trusted: bool, out: np.ndarray) -> None:
        """:meth:`step`, writing the gyro and gravity estimates into ``out`` (D,)."""
        g, w = self.step(obs, trusted)
        out[self.gyro_idx] = w
        out[self.grav_idx] = g


def gravity_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between gravity directions ``a`` and ``b`` (..., 3)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    c = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


__all__ = ["G1_FEET", "OrientationConfig", "OrientationEstimator", "gravity_error_deg"]
