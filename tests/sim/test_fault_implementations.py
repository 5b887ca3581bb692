"""Second implementations of the fault categories: each changes the physics the way it claims,
the standard 15 stay as they were."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapt.diagnose.taxonomy import SIM_FAULT_TO_CAUSE
from rapt.sim.faults import ALT_FAULT_TYPES, ALT_FAULTS, FAULTS, make_fault, parse_faults

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim import NO_RANDOMIZATION  # noqa: E402
from rapt.sim.assets import assets_available, install_hint  # noqa: E402
from rapt.sim.scene import DEFAULT_POSE, JOINTS  # noqa: E402

pytestmark = pytest.mark.skipif(
    not assets_available(), reason=f"holosoma assets missing; install with: {install_hint()}"
)

ONSET = 60
SECONDS = 2.4
STANDARD_ORDER = ("push", "payload", "friction", "gain", "motor_failure", "motor_dynamics",
                  "action_latency", "obs_latency", "sensor_noise", "sensor_bias", "frozen_sensor",
                  "obs_scaling", "obs_swap", "imu_frame", "init_state")  # fmt: skip
Q, DQ = slice(9, 38), slice(38, 67)  # q - q0 and dq in the velocity monitor observation


def _spy(fault, hook: str) -> list:
    """Record what ``fault.<hook>`` returns, with its step."""
    seen, orig = [], getattr(fault, hook)

    def wrapped(x, t):
        out = orig(x, t)
        seen.append((t, np.array(out, float).copy()))
        return out

    setattr(fault, hook, wrapped)
    return seen


def _fault(name, severity=0.8, seed=0):
    return make_fault(name, np.random.default_rng(seed), int(SECONDS / 0.02), onset=ONSET,
                      severity=severity)  # fmt: skip


def test_second_implementations_are_registered_apart_and_keep_the_cause_of_their_category():
    """'all' is still the 15 standard faults in their published order; 'alt' is the new ones,
    each mapped to the same taxonomy cause as the category it implements."""
    assert FAULTS == STANDARD_ORDER and parse_faults("all") == list(STANDARD_ORDER)
    assert parse_faults("alt") == list(ALT_FAULTS) and not set(ALT_FAULTS) & set(FAULTS)
    assert len({c.category for c in ALT_FAULT_TYPES.values()}) >= 10
    for name, cls in ALT_FAULT_TYPES.items():
        assert cls.category in FAULTS and cls.ranges and cls.implementation
        assert SIM_FAULT_TO_CAUSE[name] == SIM_FAULT_TO_CAUSE[cls.category]
        rec = make_fault(name, np.random.default_rng(3), 500).record()
        json.dumps(rec)
        assert rec["fault"] == name and rec["category"] == cls.category
        assert rec["implementation"] == cls.implementation


@pytest.mark.parametrize("name", ALT_FAULTS)
def test_second_implementation_is_nominal_before_onset_and_acts_after(walker, name):
    """Same seed with and without the fault: equal up to the onset, different after; the episode
    records the implementation."""
    nominal = walker.run(7, seconds=SECONDS)
    faulted = walker.run(7, seconds=SECONDS, fault=name, onset=ONSET, severity=0.8)
    t0 = faulted.onset
    assert t0 == (0 if ALT_FAULT_TYPES[name].kind == "init" else ONSET)
    assert np.array_equal(nominal.obs[:t0], faulted.obs[:t0])
    n = min(len(nominal.obs), len(faulted.obs))
    assert not np.array_equal(nominal.actions[t0:n], faulted.actions[t0:n])
    assert faulted.meta["fault_params"]["implementation"] == ALT_FAULT_TYPES[name].implementation


def test_policy_input_swap_reaches_the_policy_but_leaves_the_monitor_reading_unswapped(walker):
    """obs_swap_policy: the policy input has the pair exchanged, the monitor observation is the
    true reading; the sensor-layer obs_swap swaps both. The policy is restored afterwards."""
    f = _fault("obs_swap_policy", severity=0.95)
    a, b = (JOINTS.index(j) for j in f.params["joints"])
    rec = walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    p, c, o = rec.policy_obs, rec.obs_clean, rec.obs
    q_pol = p[:, 37:66]  # q - q0 in the policy input
    np.testing.assert_allclose(o, c, atol=1e-6)  # the monitor sees the truth throughout
    np.testing.assert_allclose(q_pol[ONSET:, a], c[ONSET:, Q][:, b], atol=1e-5)
    np.testing.assert_allclose(q_pol[ONSET:, b], c[ONSET:, Q][:, a], atol=1e-5)
    np.testing.assert_allclose(q_pol[:ONSET], c[:ONSET, Q], atol=1e-5)
    again = walker.run(2, seconds=1.0, randomization=NO_RANDOMIZATION)
    np.testing.assert_allclose(again.policy_obs[:, 37:66], again.obs_clean[:, Q], atol=1e-5)
    assert "observe" not in walker.policy.__dict__

    sensor = walker.run(2, seconds=SECONDS, fault="obs_swap", onset=ONSET, severity=0.95,
                        randomization=NO_RANDOMIZATION)  # fmt: skip
    np.testing.assert_allclose(sensor.obs[ONSET:, Q][:, a], sensor.obs_clean[ONSET:, Q][:, b],
                               atol=1e-5)  # fmt: skip


def test_torque_limit_clips_the_drive_while_the_pd_gains_stay(walker):
    """gain_torque_limit: after onset the chosen joints never exceed the limit (they did before),
    kp and kd are the policy's; the kp-change implementation lowers kp instead."""
    f = _fault("gain_torque_limit", severity=1.0, seed=4)
    taus = _spy(f, "torque")
    walker.run(3, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    i = [JOINTS.index(j) for j in f.params["joints"]]
    lim = f.params["limit_fraction"] * walker.g1.effort[i]
    after = np.array([tau[i] for t, tau in taus if t >= ONSET])
    before = np.array([tau[i] for t, tau in taus if t < ONSET])
    assert np.all(np.abs(after) <= lim + 1e-9) and np.any(np.abs(before) > lim)
    np.testing.assert_array_equal(walker.kp, walker.policy.kp)
    np.testing.assert_array_equal(walker.kd, walker.policy.kd)
    g = _fault("gain", severity=1.0, seed=4)
    walker.run(3, seconds=SECONDS, fault=g, randomization=NO_RANDOMIZATION)
    assert np.all(walker.kp[[JOINTS.index(j) for j in g.params["joints"]]] < walker.policy.kp[
        [JOINTS.index(j) for j in g.params["joints"]]])  # fmt: skip


def test_arm_payload_adds_mass_to_the_hand_and_not_the_torso(walker):
    """payload_arm: the wrist link is heavier by the sampled mass, the torso is not; the torso
    payload does the opposite."""
    import mujoco

    walker.run(1, seconds=SECONDS)  # the same seed's nominal masses (randomised per episode)
    base = walker.model.body_mass.copy()
    f = _fault("payload_arm", severity=0.5)
    walker.run(1, seconds=SECONDS, fault=f)
    hand = mujoco.mj_name2id(walker.model, mujoco.mjtObj.mjOBJ_BODY, f.params["body"])
    now, torso = walker.model.body_mass, walker.g1.torso
    assert now[hand] - base[hand] == pytest.approx(f.params["mass_kg"])
    assert now[torso] == base[torso]
    assert np.count_nonzero(now != base) == 1
    walker.run(1, seconds=SECONDS, fault="payload", onset=ONSET, severity=0.5)
    assert walker.model.body_mass[torso] > base[torso] and walker.model.body_mass[hand] == base[hand]


def test_sole_friction_changes_one_foot_and_not_the_floor(walker):
    """friction_sole: the chosen foot's contact pairs take the low friction; the other foot's
    pairs and the floor geom keep theirs."""
    import mujoco

    walker.run(1, seconds=SECONDS)  # the same seed's nominal friction (randomised per episode)
    floor0 = walker.model.geom_friction[walker.g1.floor].copy()
    f = _fault("friction_sole", severity=1.0)
    walker.run(1, seconds=SECONDS, fault=f)
    m = walker.model
    side = f.params["foot"]
    name = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in m.pair_geom2]
    mine = [i for i, n in enumerate(name) if n.startswith(f"{side}_foot")]
    other = [i for i, n in enumerate(name) if n.startswith("left_foot" if side == "right"
                                                           else "right_foot")]  # fmt: skip
    assert mine and other
    np.testing.assert_allclose(m.pair_friction[mine, 0], f.params["mu"])
    assert np.all(m.pair_friction[other, 0] > 0.5)
    np.testing.assert_array_equal(m.geom_friction[walker.g1.floor], floor0)


def test_locked_joint_holds_its_onset_angle_while_the_drive_still_pushes(walker):
    """motor_locked: the joint's true angle stays at its onset value (it moved before); the
    drive's torque is not zeroed (unlike motor_failure). The shared model is not changed."""
    f = _fault("motor_locked", severity=0.9, seed=1)
    taus = _spy(f, "torque")
    rec = walker.run(5, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION,
                     stop_on_fall=False)  # fmt: skip
    j = JOINTS.index(f.params["joint"])
    q = rec.obs_clean[:, Q][:, j]
    assert np.ptp(q[ONSET + 1:]) < 0.015 and np.ptp(q[:ONSET]) > 0.1
    assert np.abs([tau[j] for t, tau in taus if t > ONSET]).max() > 1.0
    jid = walker.g1.model.jnt_qposadr.tolist().index(walker.g1.qpos_adr[j])
    assert walker.g1.model.jnt_range[jid, 1] - walker.g1.model.jnt_range[jid, 0] > 0.1


def test_orientation_bias_tilts_the_gravity_reading_and_leaves_the_gyro(walker):
    """sensor_bias_imu (drift): the reported gravity direction departs from the truth by the
    drift angle, which grows; the gyro is exact."""
    rng = np.random.default_rng(0)
    f = next(g for g in (make_fault("sensor_bias_imu", rng, 120, onset=ONSET, severity=1.0)
                         for _ in range(20)) if g.params["mode"] == "drift")  # fmt: skip
    rec = walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    o, c = rec.obs, rec.obs_clean
    np.testing.assert_allclose(o[:, 0:3], c[:, 0:3], atol=1e-6)
    cos = np.sum(o[:, 3:6] * c[:, 3:6], 1) / np.linalg.norm(o[:, 3:6], axis=1)
    ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert ang[:ONSET].max() < 1e-2
    t = np.arange(ONSET, len(o))
    np.testing.assert_allclose(ang[ONSET:], [f.angle_deg(k) for k in t], atol=0.05)
    assert ang[-1] > ang[ONSET] + 1.0


def test_joint_encoder_latency_delays_joints_but_not_the_imu(walker):
    """obs_latency_joints: reported joint positions are the truth of k steps earlier; gyro and
    gravity are on time."""
    f = _fault("obs_latency_joints", severity=1.0)
    k = f.params["steps"]
    rec = walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    o, c = rec.obs, rec.obs_clean
    np.testing.assert_allclose(o[ONSET:, Q], c[ONSET - k : len(c) - k, Q], atol=1e-6)
    np.testing.assert_allclose(o[:, 0:6], c[:, 0:6], atol=1e-6)


def test_jittered_action_latency_applies_earlier_actions_within_the_delay_in_order(walker):
    """action_latency_jitter: every applied action is one the policy sent at most k steps
    earlier, never older than the one applied before, and the delay varies."""
    f = _fault("action_latency_jitter", severity=1.0)
    k = f.params["max_steps"]
    applied = _spy(f, "command")
    rec = walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    acts = rec.actions.astype(float)
    lags, last = [], -1
    for t, a in applied:
        if t < ONSET:
            continue
        src = [s for s in range(max(0, t - k), t + 1) if np.allclose(acts[s], a, atol=1e-6)]
        assert src, f"step {t}: the applied action is none of the last {k + 1}"
        assert src[-1] >= last
        last = src[-1]
        lags.append(t - src[-1])
    assert max(lags) <= k and len(set(lags)) > 1


def test_deadband_drops_small_torques_and_shrinks_large_ones(walker):
    """motor_deadband: leg torques below the band become zero, larger ones lose the band."""
    f = _fault("motor_deadband", severity=0.5)
    band = f.params["band_nm"]
    out = _spy(f, "torque")
    walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    legs = np.array([tau[:12] for t, tau in out if t >= ONSET])
    nonzero = np.abs(legs[legs != 0])
    assert (legs == 0).mean() > 0.05 and nonzero.size and nonzero.min() > 0
    arms = np.array([tau[12:] for t, tau in out if t >= ONSET])
    assert (arms == 0).mean() < 0.01 and band > 1


def test_dead_encoder_reads_zero_instead_of_its_last_value(walker):
    """frozen_sensor_zero: the dead joints report q = 0 rad (so q - q0 = -q0) and dq = 0."""
    f = _fault("frozen_sensor_zero", severity=1.0, seed=2)
    i = [JOINTS.index(j) for j in f.params["joints"]]
    rec = walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    o = rec.obs
    np.testing.assert_allclose(o[ONSET:, Q][:, i], np.broadcast_to(-DEFAULT_POSE[i],
                               (len(o) - ONSET, len(i))), atol=1e-6)  # fmt: skip
    assert np.all(o[ONSET:, DQ][:, i] == 0)


def test_hand_push_pushes_the_wrist_not_the_torso(walker):
    """push_arm: the wrench goes to the sampled wrist body, for its duration only."""
    import mujoco

    f = _fault("push_arm", severity=1.0)
    walker.run(2, seconds=SECONDS, fault=f)
    hand = mujoco.mj_name2id(walker.model, mujoco.mjtObj.mjOBJ_BODY, f.params["body"])
    body, w = f.wrench(ONSET)
    assert body == hand != walker.g1.torso and np.linalg.norm(w[:3]) == pytest.approx(200)
    assert f.wrench(ONSET - 1) is None and f.wrench(ONSET + f._steps()) is None


def test_spikes_hit_a_fraction_of_channels_by_their_probability(walker):
    """sensor_noise_spikes: after onset, about p of the joint readings differ from the truth."""
    f = _fault("sensor_noise_spikes", severity=1.0)
    rec = walker.run(2, seconds=SECONDS, fault=f, randomization=NO_RANDOMIZATION)
    hit = np.abs(rec.obs[ONSET:, Q] - rec.obs_clean[ONSET:, Q]) > 1e-6
    assert abs(hit.mean() - f.params["p"]) < 0.03
    assert np.abs(rec.obs[:ONSET, Q] - rec.obs_clean[:ONSET, Q]).max() < 1e-6


def test_arm_initial_state_offsets_arms_and_waist_and_leaves_the_legs(walker):
    """init_state_arms: at step 0 the arm and waist joints are away from the nominal start, the
    legs are not."""
    nominal = walker.run(4, seconds=0.1, randomization=NO_RANDOMIZATION)
    rec = walker.run(4, seconds=0.1, fault="init_state_arms", severity=1.0,
                     randomization=NO_RANDOMIZATION)  # fmt: skip
    d = np.abs(rec.obs_clean[0, Q] - nominal.obs_clean[0, Q])
    assert d[:12].max() < 1e-6 and d[12:].max() > 0.2


def test_collect_alt_keeps_each_implementation_in_the_episode_meta():
    """`collect(faults='alt')` cycles the second implementations; each episode's meta names its
    category and implementation, and its fault name maps to the category's cause."""
    from rapt.sim.collect import collect

    eps = collect(episodes=len(ALT_FAULTS), seconds=0.5, faults="alt", seed=1, progress=False,
                  stop_on_fall=False)  # fmt: skip
    planned = [m.get("fault_not_reached") or f for f, m in zip(eps.faults, eps.meta, strict=True)]
    assert planned == list(ALT_FAULTS)
    for m in eps.meta:
        fp = m["fault_params"]
        assert fp["category"] == ALT_FAULT_TYPES[fp["fault"]].category


def test_sole_friction_on_the_mjlab_model_leaves_the_other_foot_its_friction():
    """mjlab's feet collide dynamically (no pairs; MuJoCo takes the larger friction): the floor
    drops to mu, the other foot's geoms take the floor's old value, the chosen foot stays at 0."""
    import mujoco

    from rapt.sim import Simulator
    from rapt.sim.assets import mjlab_available

    if not mjlab_available():
        pytest.skip("mjlab assets missing")
    sim = Simulator("velocity", "ppo", robot_model="mjlab")
    sim.run(1, seconds=SECONDS)
    floor0 = sim.model.geom_friction[sim.g1.floor, 0]
    f = _fault("friction_sole", severity=1.0)
    sim.run(1, seconds=SECONDS, fault=f)
    m, side = sim.model, f.params["foot"]
    other = "left" if side == "right" else "right"
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
    mine = [g for g, n in enumerate(names) if n.startswith(f"{side}_foot")]
    theirs = [g for g, n in enumerate(names) if n.startswith(f"{other}_foot")]
    assert m.npair == 0 and mine and theirs
    assert m.geom_friction[sim.g1.floor, 0] == pytest.approx(f.params["mu"])
    np.testing.assert_allclose(m.geom_friction[theirs, 0], floor0)
    assert np.all(m.geom_friction[mine, 0] < f.params["mu"] + 1e-9)
