"""sim -> DDS -> policy node -> DDS -> sim, with rapt serve listening: three processes, loopback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="rapt serve needs the dds extra: pip install 'rapt-monitor[dds]'")
pytest.importorskip("mujoco", reason="the G1 simulator needs the sim extra")


@pytest.mark.slow
def test_faulted_sim_walk_over_dds_alarms_after_onset_and_matches_offline(
    g1_ckpt_dir, domain, tmp_path
):
    """A sensor bias injected in the simulator at 2 s is seen by the served monitor (alarm after
    the onset, none before), and the served verdicts equal offline scoring of the same stream.

    The simulator steps on each command's receipt (``--lockstep``), so the pairing of states and
    commands does not depend on how busy the machine is."""
    from rapt.monitor import Monitor
    from rapt.sim.assets import assets_available
    from rapt.sim.collect import episode_seed

    if not assets_available():
        pytest.skip("G1 assets missing: rapt sim install-assets")
    sim_f, srv_f = tmp_path / "sim.npz", tmp_path / "served.npz"
    seed = episode_seed(11, 0)  # a walk like the monitor's calibration walks (g1_nominal)
    cmd = [sys.executable, "-m", "rapt.cli.main", "sim", "serve", "--monitor", str(g1_ckpt_dir),
           "--seconds", "4", "--seed", str(seed), "--fault", "sensor_bias", "--onset-s", "2",
           "--severity", "1", "--domain", str(domain), "--interface", "lo", "--lockstep",
           "--record", str(sim_f), "--serve-record", str(srv_f)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    sim, srv = np.load(sim_f), np.load(srv_f)
    onset = int(sim["onset"])
    assert int(sim["held_commands"]) == 0, "the simulator stepped without its command"
    assert onset == 100

    # what rapt serve scored is what the simulator's sensors reported, tick for tick
    scored = srv["scored"]
    steps = srv["tick"][scored] // 20
    assert len(steps) >= 0.8 * sim["obs"].shape[0], "too many states lost or unscored"
    seg_start = srv["t"][scored] == 0
    # a tick scored with the previous command (none reached rapt serve in time: its bus, not the
    # simulator's) differs from the simulator there and, through the last action, one tick later
    late = srv["late"][scored]
    same = ~(late | np.r_[False, late[:-1]])
    assert same.mean() >= 0.95, f"{int((~same).sum())} of {same.size} ticks paired late"
    lag = np.array([n.startswith("act_") for n in Monitor.from_checkpoint(g1_ckpt_dir).dim_names])
    diff = np.abs(srv["obs"] - sim["obs"][steps])
    diff[np.ix_(seg_start, lag)] = 0.0  # the last action reads 0 at a segment start, as offline
    assert diff[same].max() < 1e-5
    np.testing.assert_allclose(srv["actions"][same], sim["actions"][steps][same], atol=1e-5)

    # offline scoring of the same stream (resets where rapt serve reset) gives the same verdicts
    mon = Monitor.from_checkpoint(g1_ckpt_dir)
    risk, anomaly = [], []
    for k, (o, a) in enumerate(zip(srv["obs"], srv["actions"])):
        if seg_start[k]:
            mon.reset()
        v = mon.step(o, a)
        risk.append(v.risk)
        anomaly.append(v.is_anomaly)
    np.testing.assert_array_equal(risk, srv["risk"][scored])
    np.testing.assert_array_equal(anomaly, srv["is_anomaly"][scored])

    alarm_steps = steps[np.asarray(anomaly)]
    assert alarm_steps.size and alarm_steps.min() >= onset, f"alarms at {alarm_steps[:5]}"
