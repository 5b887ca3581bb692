"""The kinematic orientation estimate: accuracy on a simulated G1 walk, the gyro bias, torch-free."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from rapt.channels import ChannelSchema, ChannelSpec
from rapt.errors import ConfigError

mujoco = pytest.importorskip("mujoco")

# A small biped: a free base, two 6-joint legs (hip pitch/roll/yaw, knee, ankle pitch/roll), feet
# whose frames are level at the zero pose (as the G1's are).
_LEG = """
<body name="{s}_thigh" pos="0 {y} -0.05">
  <joint name="{s}_hip_pitch" axis="0 1 0"/><joint name="{s}_hip_roll" axis="1 0 0"/>
  <joint name="{s}_hip_yaw" axis="0 0 1"/>
  <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03"/>
  <body name="{s}_shin" pos="0 0 -0.3">
    <joint name="{s}_knee" axis="0 1 0"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03"/>
    <body name="{s}_foot" pos="0 0 -0.3">
      <joint name="{s}_ankle_pitch" axis="0 1 0"/><joint name="{s}_ankle_roll" axis="1 0 0"/>
      <geom type="box" size="0.08 0.04 0.01" pos="0.03 0 -0.03"/>
    </body>
  </body>
</body>"""
BIPED = f"""<mujoco><worldbody><body name="base" pos="0 0 0.7"><freejoint/>
<geom type="box" size="0.1 0.15 0.05"/>{_LEG.format(s="l", y=0.1)}{_LEG.format(s="r", y=-0.1)}
</body></worldbody></mujoco>"""
LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
JOINTS = [f"{s}_{j}" for s in "lr" for j in LEG_JOINTS]


def _schema() -> ChannelSchema:
    specs = [ChannelSpec(f"gyro_{a}", "gyro", axis=a, group="imu") for a in "xyz"]
    specs += [ChannelSpec(f"grav_{a}", "gravity", axis=a, group="imu") for a in "xyz"]
    specs += [ChannelSpec(f"q_{j}", "joint_pos", joint=j) for j in JOINTS]
    specs += [ChannelSpec(f"dq_{j}", "joint_vel", joint=j) for j in JOINTS]
    return ChannelSchema(tuple(specs), source="test")


def _estimator(**kw):
    from rapt.monitor.orientation import OrientationEstimator

    kw = {"feet": ("l_foot", "r_foot"), "base": "base"} | kw
    return OrientationEstimator(mujoco.MjModel.from_xml_string(BIPED), _schema(), **kw)


def test_tilt_and_rate_of_a_flat_stance_foot_are_the_base_orientation_and_rate():
    """Base pitched 10 deg and rolled -5 deg about a left foot flat on the ground, the base turning
    while the foot stays still: the estimate gives the true gravity direction and base rate from
    the joints alone (the IMU channels are not read), the right foot lifted out of contact."""
    from rapt.monitor.orientation import gravity_error_deg

    m = mujoco.MjModel.from_xml_string(BIPED)
    d = mujoco.MjData(m)
    jadr = {j: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS}
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "l_foot")
    est = _estimator()
    rng = np.random.default_rng(0)
    q = {j: 0.0 for j in JOINTS}
    q.update(l_hip_pitch=-0.3 + 0.1745, l_knee=0.6, l_ankle_pitch=-0.3, l_hip_roll=-0.0873,
             r_hip_pitch=-0.6, r_knee=1.2, r_ankle_pitch=-0.3)  # right leg folded up: swing
    dq = {j: float(rng.normal(0, 0.3)) if j.startswith("l_") else 0.0 for j in JOINTS}
    obs = np.zeros(6 + 24)
    obs[3:6] = (0.3, -0.2, -0.93)  # an IMU that lies: not used with trust_imu=False
    for k, j in enumerate(JOINTS):
        obs[6 + k], obs[18 + k] = q[j], dq[j]
    g, w = (x.copy() for x in est.step(obs, trust_imu=False))
    # the truth: put the base where the left foot is level, move the joints, difference the pose
    for j in JOINTS:
        d.qpos[jadr[j]] = q[j]
    d.qpos[3:7] = (1, 0, 0, 0)
    mujoco.mj_kinematics(m, d)
    r_bf = d.xmat[foot].reshape(3, 3).copy()  # foot in the base frame (base level at the origin)
    true_g = r_bf @ np.array([0.0, 0.0, -1.0])  # base orientation R_wb = R_bf^T (foot level)
    assert gravity_error_deg(true_g, np.array([0.0, 0.0, -1.0])) > 8.0  # the base really is tilted
    assert gravity_error_deg(g, true_g) < 1e-6
    h = 1e-6
    for j in JOINTS:
        d.qpos[jadr[j]] = q[j] + h * dq[j]
    mujoco.mj_kinematics(m, d)
    r_bf2 = d.xmat[foot].reshape(3, 3)
    # base orientation R_wb(t) = R_bf(t)^T (the foot is fixed); body rate = vee(R_wb^T dR_wb/dt)
    dr = (r_bf2.T - r_bf.T) / h
    omega = r_bf @ dr
    true_w = np.array([omega[2, 1], omega[0, 2], omega[1, 0]])
    np.testing.assert_allclose(w, true_w, atol=1e-4)
    assert np.linalg.norm(true_w) > 0.1
    assert est.stance == 0


def test_estimate_config_errors_name_the_problem():
    from rapt.monitor.orientation import OrientationConfig, OrientationEstimator

    with pytest.raises(ConfigError, match="tilt_tau_s"):
        OrientationConfig(tilt_tau_s=0.0)
    with pytest.raises(ConfigError, match="no body"):
        _estimator(base="pelvis")
    schema = ChannelSchema(tuple(s for s in _schema().channels if s.role != "gyro"), source="t")
    with pytest.raises(ConfigError, match="gyro axes"):
        OrientationEstimator(mujoco.MjModel.from_xml_string(BIPED), schema,
                             feet=("l_foot", "r_foot"), base="base")  # fmt: skip


def test_the_estimate_imports_no_torch():
    """With torch made unimportable, the estimate and a substitution fed by it build and step."""
    code = f"""
import sys
sys.modules['torch'] = None  # any 'import torch' now raises ImportError
sys.path.insert(0, {str(__file__.rsplit('/', 1)[0])!r})
import numpy as np
from test_orientation import BIPED, _schema, _estimator
from rapt.monitor.substitute import ChannelSubstitution
est = _estimator()
schema = _schema()
d = len(schema)
sub = ChannelSubstitution(schema, np.full(d, -9.0), np.full(d, 9.0), 0.02, estimate=est)
sub.reset()
obs = np.zeros(d, np.float32); obs[5] = -1.0
for t in range(5):
    out = sub.begin(obs, np.zeros(d, np.float32), np.ones(d, np.float32))
    sub.flag(['grav_x'])
assert sub.active[:6].all() and abs(out[5] + 1.0) < 1e-3, out[:6]
assert 'torch' not in [k for k, v in sys.modules.items() if v is not None]
print('ok')
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok")


# ---------------------------------------------------------------- on the simulated G1


def _g1():
    from rapt.sim.assets import assets_available

    if not assets_available():
        pytest.skip("G1 assets not installed (rapt sim install-assets)")
    from rapt.sim import Simulator
    from rapt.sim.safety import orientation_estimate

    sim = Simulator("velocity", "ppo")
    return sim, orientation_estimate(sim)


def _errors(est, rec, trust_imu=True):
    from rapt.monitor.orientation import gravity_error_deg
    from rapt.sim._math import projected_gravity

    est.reset()
    out = [tuple(x.copy() for x in est.step(o, trust_imu)) for o in rec.obs]
    g, w = (np.array(x) for x in zip(*out))
    true_g = np.array([projected_gravity(q) for q in rec.base_state[:, 3:7].astype(np.float64)])
    return gravity_error_deg(g, true_g), np.linalg.norm(w - rec.base_state[:, 10:13], axis=1), true_g


@pytest.mark.slow
def test_estimate_tracks_the_true_orientation_on_a_simulated_walk():
    """A 10-s nominal walk (noisy encoders and gyro): the fused estimate and the kinematics alone
    (IMU ignored) both stay within the issue's bounds (median 3 deg, p99 8 deg) of the true pelvis
    gravity direction, and well inside the error of assuming the pelvis upright."""
    from rapt.monitor.orientation import gravity_error_deg

    sim, est = _g1()
    rec = sim.run(5, 10.0)
    assert rec.fall_step < 0
    fused, _, true_g = _errors(est, rec)
    kin, kin_rate, _ = _errors(est, rec, trust_imu=False)
    upright = gravity_error_deg(true_g, np.array([0.0, 0.0, -1.0]))
    for e in (fused, kin):
        assert np.median(e) <= 3.0 and np.percentile(e, 99) <= 8.0, (np.median(e), np.percentile(e, 99))
        assert np.median(e) < 0.5 * np.median(upright)
    assert np.median(kin_rate) < 0.25  # rad/s, the gyro rebuilt from the joint velocities


@pytest.mark.slow
def test_a_gyro_bias_is_learned_against_the_kinematic_rate():
    """A constant 0.3 rad/s offset added to the gyro of a recorded walk: within 10 s the bias
    state holds it (the bias-corrected gyro tracks the true rate), without it it would not."""
    sim, est = _g1()
    rec = sim.run(6, 10.0)
    bias = np.array([0.3, -0.3, 0.3])
    rec.obs[:, 0:3] += bias
    _, rate_err, _ = _errors(est, rec)
    np.testing.assert_allclose(est.bias, bias, atol=0.06)
    assert np.median(rate_err[-100:]) < 0.15 < np.linalg.norm(bias)


def test_a_named_imu_keeps_a_consistent_gravity_reading_and_loses_a_rotated_or_frozen_one():
    """The biped standing level on its left foot (gravity straight down in the base frame): with
    the IMU named, a gravity reading that agrees with the kinematic tilt is passed through after
    the 0.1-s judgement (a gyro fault leaves it right); one rotated 10 deg, or frozen, is
    replaced by the kinematic tilt."""
    from rapt.monitor.orientation import gravity_error_deg

    rng = np.random.default_rng(1)
    level = np.zeros(30)
    level[3:6] = (0.0, 0.0, -1.0)
    level[6 + 6 : 6 + 12] = (-0.6, 0.0, 0.0, 1.2, -0.6, 0.0)  # right leg folded: left stance
    tilted = np.array([np.sin(np.radians(10.0)), 0.0, -np.cos(np.radians(10.0))])
    got = {}
    for case in ("agrees", "rotated", "frozen"):
        est = _estimator()
        for t in range(20):
            o = level.copy()
            o[0:3] = rng.normal(0, 0.02, 3)  # a live gyro
            o[3:6] += rng.normal(0, 0.003, 3) if case != "frozen" else 0.0
            if case == "rotated":
                o[3:6] = tilted + rng.normal(0, 0.003, 3)
            g, _ = est.step(o, trust_imu=t < 5)
        got[case] = (g.copy(), o[3:6] / np.linalg.norm(o[3:6]), est.gravity_reading_ok)
    g, reading, ok = got["agrees"]
    assert ok and np.allclose(g, reading)
    for case in ("rotated", "frozen"):
        g, reading, ok = got[case]
        assert not ok and gravity_error_deg(g, np.array([0.0, 0.0, -1.0])) < 0.5
    assert gravity_error_deg(got["rotated"][1], np.array([0.0, 0.0, -1.0])) > 9.0
