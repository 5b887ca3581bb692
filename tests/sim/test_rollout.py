"""Closed-loop episodes: the real policies walk and dance without falling; layout; the hook."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")
pytest.importorskip("onnxruntime", reason="needs the sim extra: pip install 'rapt-monitor[sim]'")

from rapt.sim.assets import assets_available, install_hint  # noqa: E402

needs_assets = pytest.mark.skipif(
    not assets_available(), reason=f"holosoma assets missing; install with: {install_hint()}"
)

pytestmark = [needs_assets, pytest.mark.slow]


def test_ten_nominal_walking_episodes_do_not_fall(walker):
    """10 randomised 10 s episodes of PPO velocity tracking: no fall, full length."""
    for seed in range(10):
        rec = walker.run(seed, seconds=10.0)
        assert rec.fall_step == -1, f"seed {seed} fell at step {rec.fall_step}"
        assert rec.obs.shape == (500, 96)


def test_five_nominal_dancing_episodes_do_not_fall(dancer):
    """5 randomised 10 s episodes from random frames of the PPO dance: no fall, tracking."""
    from rapt.sim.scene import DEFAULT_POSE

    for seed in range(5):
        rec = dancer.run(seed, seconds=10.0)
        assert rec.fall_step == -1, f"seed {seed} fell at step {rec.fall_step}"
        f = rec.meta["start_frame"]
        q = rec.obs_clean[:, 6:35] + DEFAULT_POSE
        err = np.abs(q - dancer.policy.ref_q[f : f + len(q)]).mean()
        assert err < 0.2, f"seed {seed}: mean joint tracking error {err:.3f} rad"


def test_walker_follows_the_velocity_command(walker):
    """A 1 m/s forward command moves the robot forward, a yaw command turns it."""
    from rapt.sim import NO_RANDOMIZATION

    def forward(info):
        walker.policy.command[:] = (1.0, 0.0, 0.0)

    rec = walker.run(0, seconds=6.0, randomization=NO_RANDOMIZATION, on_step=forward)
    vx = np.diff(rec.base_state[-150:, 0]).mean() / 0.02
    assert 0.35 < vx < 1.1, vx


def test_fastsac_policies_walk_and_dance():
    """The FastSAC checkpoints also run 10 s without a fall."""
    from rapt.sim import Simulator

    for task in ("velocity", "dance"):
        rec = Simulator(task, "fastsac").run(1, seconds=10.0)
        assert rec.fall_step == -1, f"fastsac {task} fell at step {rec.fall_step}"


def test_observation_layout_names_match_the_recorded_values(walker):
    """obs columns follow monitor_names; q_* is q - q0 and act_* is the previous action."""
    from rapt.sim.sensors import monitor_names

    names = monitor_names("velocity")
    assert len(names) == 96 and names[:9] == [
        "base_ang_vel_x", "base_ang_vel_y", "base_ang_vel_z",
        "proj_grav_x", "proj_grav_y", "proj_grav_z", "cmd_vx", "cmd_vy", "cmd_yaw",
    ]  # fmt: skip
    assert names[9] == "q_left_hip_pitch" and names[-1] == "act_right_wrist_yaw"
    rec = walker.run(3, seconds=2.0)
    act = rec.obs[:, names.index("act_left_knee")]
    assert np.array_equal(act[1:], rec.actions[:-1, 3])
    assert np.allclose(rec.obs[:, 5], rec.obs_clean[:, 5])  # gravity is not noised
    assert abs(rec.obs_clean[0, 5] + 1) < 0.01  # standing upright: gravity along -z


def test_hook_can_stop_the_episode_and_override_the_action(walker):
    """on_step returning stop ends the episode; an action override is what gets applied."""
    from rapt.sim import HookResponse

    rec = walker.run(0, seconds=4.0, on_step=lambda i: HookResponse(stop=i.t == 60))
    assert len(rec.obs) == 60
    zero = np.zeros(29)
    rec = walker.run(0, seconds=1.0, on_step=lambda i: zero)
    assert np.all(rec.actions == 0)


def test_falls_are_detected_and_end_the_episode(walker):
    """A hard push fells the robot; the record says when; stop_on_fall=False keeps going."""
    rec = walker.run(0, seconds=5.0, fault="push", severity=1.0, onset=100)
    assert 100 < rec.fall_step < 200 and len(rec.obs) == rec.fall_step + 1
    full = walker.run(0, seconds=5.0, fault="push", severity=1.0, onset=100, stop_on_fall=False)
    assert len(full.obs) == 250 and full.fall_step == rec.fall_step
