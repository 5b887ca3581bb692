"""The streaming monitor: equal to offline scoring, robust to bad input, torch-free."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from rapt.calibrate import Calibration
from rapt.monitor import BatchMonitor, Monitor, Scorer


@pytest.mark.parametrize("which", ["recon_dir", "dynamics_dir"])
def test_streaming_scores_equal_offline_batch_scores(which, request, test_set):
    """Scores streamed step by step equal the offline batch scores of the same episodes."""
    path = request.getfixturevalue(which)
    mon = Monitor.from_checkpoint(path)
    offline = Scorer(mon._batch.scorer.ckpt).score_episodes(test_set.select([0, 45]))
    for k, i in enumerate([0, 45]):
        ep = test_set[i]
        mon.reset()
        streamed = np.stack([mon.step(ep.obs[t], ep.actions[t]).scores for t in range(ep.length)])
        scores, _, valid = offline[k]
        np.testing.assert_allclose(streamed[valid], scores[valid], rtol=1e-4, atol=1e-4)


def test_verdict_risk_matches_offline_episode_risk(dynamics_dir, dynamics_ckpt, test_set):
    """The streamed risk and alarm are the offline evaluation's, step for step."""
    from rapt.evaluate.report import episode_risks

    i = 50
    risk = episode_risks(dynamics_ckpt, test_set.select([i]))[0]
    mon = Monitor.from_checkpoint(dynamics_dir)
    ep = test_set[i]
    streamed = np.array([mon.step(ep.obs[t], ep.actions[t]).risk for t in range(ep.length)])
    finite = np.isfinite(risk) & (risk > -np.inf)
    np.testing.assert_allclose(streamed[finite], risk[finite], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "bad, reason",
    [
        (lambda o: np.full_like(o, np.nan), "NaN"),
        (lambda o: np.where(np.arange(o.size) == 2, np.inf, o), "Inf"),
        (lambda o: o[:-1], "shape"),
        (lambda o: "not numbers", "not numeric"),
        (lambda o: None, "not numeric"),
    ],
    ids=["nan", "inf", "short", "string", "none"],
)
def test_bad_input_is_flagged_and_monitor_keeps_working(recon_dir, test_set, bad, reason):
    """Bad input returns an anomaly with a data-quality reason; later steps score as before."""
    ep = test_set[0]
    mon = Monitor.from_checkpoint(recon_dir)
    for t in range(10):
        mon.step(ep.obs[t])
    v = mon.step(bad(ep.obs[10]))
    assert v.is_anomaly and v.data_quality is not None and reason in v.data_quality
    assert v.gate == "data_quality"
    # the bad step did not touch the state: skipping it gives the reference's scores
    ref = Monitor.from_checkpoint(recon_dir)
    for t in range(20):
        if t != 10:
            expected = ref.step(ep.obs[t]).scores
            if t > 10:
                np.testing.assert_allclose(mon.step(ep.obs[t]).scores, expected, rtol=1e-5, atol=1e-5)


def test_dynamics_monitor_flags_missing_action(dynamics_dir, test_set):
    mon = Monitor.from_checkpoint(dynamics_dir)
    v = mon.step(test_set[0].obs[0])
    assert v.is_anomaly and "action" in v.data_quality


def test_batched_monitor_with_resets_equals_independent_monitors(dynamics_dir, dynamics_ckpt, test_set):
    """N streams with per-environment resets score like N separate single monitors."""
    eps = [test_set[i] for i in (0, 41, 60)]
    batch = BatchMonitor.from_checkpoint(dynamics_dir, num_envs=3)
    singles = [Monitor.from_checkpoint(dynamics_dir) for _ in eps]
    for t in range(120):
        reset = np.array([t == 0, t == 50, t == 0])
        if t == 50:
            singles[1].reset()
        obs = np.stack([e.obs[t] for e in eps])
        act = np.stack([e.actions[t] for e in eps])
        bv = batch.step(obs, act, reset=reset)
        for k, (m, e) in enumerate(zip(singles, eps)):
            v = m.step(e.obs[t], e.actions[t])
            assert bv.is_anomaly[k] == v.is_anomaly
            np.testing.assert_allclose(bv.risk[k], v.risk, rtol=1e-4, atol=1e-5)


def test_faulted_episode_names_the_faulted_channel(dynamics_dir, test_set):
    """On a sensor-bias episode, the first alarm's triggering dimensions include the biased sensor."""
    mon = Monitor.from_checkpoint(dynamics_dir)
    hits = 0
    for i in np.flatnonzero(np.array(test_set.faults) == "bias"):
        ep = test_set[int(i)]
        mon.reset()
        names = mon.dim_names
        for t in range(ep.length):
            v = mon.step(ep.obs[t], ep.actions[t])
            if v.is_anomaly and t >= ep.onset:
                hits += names[ep.meta["channel"]] in v.triggered
                break
    assert hits >= 5  # of 10 bias episodes


def test_monitor_import_and_step_never_import_torch(dynamics_dir, test_set):
    """With torch made unimportable, the monitor loads and steps."""
    obs = test_set[0].obs[0].tolist()
    act = test_set[0].actions[0].tolist()
    code = f"""
import sys
sys.modules['torch'] = None  # any 'import torch' now raises ImportError
from rapt.monitor import Monitor
m = Monitor.from_checkpoint({str(dynamics_dir)!r})
for _ in range(3):
    v = m.step({obs}, {act})
assert 'torch' not in [k for k, v in sys.modules.items() if v is not None]
print('ok', v.risk)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok")


def test_uncalibrated_checkpoint_says_how_to_calibrate(tmp_path, dynamics_ckpt):
    from dataclasses import replace

    from rapt.errors import NotFittedError

    path = replace(dynamics_ckpt, calibration=None).save(tmp_path / "raw")
    with pytest.raises(NotFittedError, match="rapt calibrate"):
        Monitor.from_checkpoint(path)


def test_calibration_round_trips_through_json(dynamics_ckpt):
    cal = Calibration.from_dict(dynamics_ckpt.calibration)
    assert Calibration.from_dict(cal.to_dict()).to_dict() == cal.to_dict()


def test_staleness_check_flags_a_frozen_sensor_and_a_stuck_clock(dynamics_dir, test_set):
    """With check_staleness, a channel frozen past its nominal maximum and a repeated timestamp alarm."""
    mon = Monitor.from_checkpoint(dynamics_dir, check_staleness=True)
    ep = test_set[0]
    frozen = [mon.step(np.r_[ep.obs[0][:1], ep.obs[t][1:]], ep.actions[t], timestamp=t * 0.02)
              for t in range(200)]
    assert any(v.data_quality and "frozen" in v.data_quality for v in frozen)
    mon.reset()
    ok = [mon.step(ep.obs[t], ep.actions[t], timestamp=t * 0.02) for t in range(200)]
    assert not any(v.data_quality for v in ok)
    v = mon.step(ep.obs[200], ep.actions[200], timestamp=199 * 0.02)
    assert v.is_anomaly and "stale" in v.data_quality


def test_staleness_check_is_on_by_default_where_the_calibration_measured_it(dynamics_dir, test_set):
    """A calibrated checkpoint's monitor flags a frozen channel unasked; check_staleness=False does not."""
    ep = test_set[0]
    frozen_obs = [np.r_[ep.obs[0][:1], ep.obs[t][1:]] for t in range(200)]
    default = Monitor.from_checkpoint(dynamics_dir)
    assert Monitor.from_checkpoint(dynamics_dir).calibration.staleness is not None
    seen = [default.step(o, ep.actions[t]).data_quality for t, o in enumerate(frozen_obs)]
    assert any(q and "frozen" in q for q in seen)
    off = Monitor.from_checkpoint(dynamics_dir, check_staleness=False)
    seen = [off.step(o, ep.actions[t]).data_quality for t, o in enumerate(frozen_obs)]
    assert not any(q and "frozen" in q for q in seen)


def test_batch_monitor_flags_the_frozen_environment_alone_as_the_single_monitor_does(dynamics_dir,
                                                                                    test_set):  # fmt: skip
    """check_staleness on three environments: only the one with a stuck channel is flagged, on the
    same steps as the single-robot monitor; a reset clears its counters."""
    from rapt.monitor.monitor import BatchMonitor

    eps = [test_set[i] for i in range(3)]
    obs = np.stack([e.obs[:200] for e in eps])  # (3, 200, D)
    obs[1, 50:, 0] = obs[1, 50, 0]
    act = np.stack([e.actions[:200] for e in eps])
    batch = BatchMonitor.from_checkpoint(dynamics_dir, num_envs=3, check_staleness=True)
    flagged = np.array([[bool(r and "frozen" in r) for r in batch.step(obs[:, t], act[:, t]).reason]
                        for t in range(200)])  # fmt: skip
    assert not flagged[:, [0, 2]].any() and flagged[:, 1].any()
    single = Monitor.from_checkpoint(dynamics_dir)
    alone = [bool(single.step(obs[1, t], act[1, t]).data_quality) for t in range(200)]
    assert flagged[:, 1].tolist() == alone
    batch.reset(np.array([False, True, False]))
    v = batch.step(obs[:, 199], act[:, 199])
    assert v.reason[1] is None and not v.is_anomaly[1]
    assert BatchMonitor.from_checkpoint(dynamics_dir, num_envs=3).staleness is None
    # a Monitor over a guarded batch runs one guard, its own: the batch's is handed over
    inner = BatchMonitor.from_checkpoint(dynamics_dir, check_staleness=True)
    guard = inner.staleness
    wrapped = Monitor(inner, backend="numpy")
    assert inner.staleness is None and wrapped._guard is guard
    assert [bool(wrapped.step(obs[1, t], act[1, t]).data_quality) for t in range(200)] == alone
    assert Monitor(BatchMonitor.from_checkpoint(dynamics_dir, check_staleness=True),
                   check_staleness=False)._guard is None  # fmt: skip


def test_persistence_and_latching_match_offline_and_hold_until_clear(dynamics_ckpt, test_set, tmp_path):
    """With 3-of-5 persistence and latching, streamed alarms follow the offline risk and stay raised."""
    from dataclasses import replace

    from rapt.calibrate.gates import GateConfig
    from rapt.evaluate.report import episode_risks
    from rapt.monitor.calibrate import calibrate_checkpoint

    nominal = test_set.select(range(40))
    ck, _ = calibrate_checkpoint(replace(dynamics_ckpt, calibration=None), nominal,
                                 GateConfig(persistence_k=3, persistence_n=5, latch=True))
    path = ck.save(tmp_path / "ck")
    i = 44  # a faulted episode
    offline = episode_risks(ck, test_set.select([i]))[0]
    mon = Monitor.from_checkpoint(path)
    ep = test_set[i]
    vs = [mon.step(ep.obs[t], ep.actions[t]) for t in range(ep.length)]
    np.testing.assert_allclose([v.risk for v in vs], offline, rtol=1e-4, atol=1e-5)
    first = int(np.argmax(offline > 1.0))
    assert offline.max() > 1.0
    assert all(v.is_anomaly for v in vs[first:])  # latched
    assert not any(v.is_anomaly for v in vs[:first])
    # on a nominal episode: one NaN step latches the alarm until clear()
    nom = test_set[0]
    mon.reset()
    calm = [mon.step(nom.obs[t], nom.actions[t]) for t in range(50)]
    assert not any(v.is_anomaly for v in calm)
    mon.step(np.full_like(nom.obs[50], np.nan), nom.actions[50])
    held = [mon.step(nom.obs[t], nom.actions[t]) for t in range(51, 60)]
    assert all(v.is_anomaly for v in held) and all(v.risk < 1.0 for v in held)
    mon.clear()
    assert not mon.step(nom.obs[60], nom.actions[60]).is_anomaly


def test_torch_batch_monitor_matches_numpy_batch_monitor(dynamics_dir, dynamics_ckpt, test_set):
    """Tensor input on the torch monitor gives the numpy monitor's risks and alarms, with resets."""
    import torch

    from rapt.monitor.torch_batch import TorchBatchMonitor

    eps = [test_set[i] for i in (0, 41, 60, 75)]
    ref = BatchMonitor.from_checkpoint(dynamics_dir, num_envs=4)
    tm = TorchBatchMonitor(dynamics_ckpt, num_envs=4)
    for t in range(150):
        reset = np.array([t == 0, t in (0, 70), t == 0, t == 0])
        obs = np.stack([e.obs[t] for e in eps])
        if t == 30:
            obs[2, 3] = np.nan
        act = np.stack([e.actions[t] for e in eps])
        a = ref.step(obs, act, reset=reset)
        b = tm.step(torch.from_numpy(obs), torch.from_numpy(act), reset=torch.from_numpy(reset))
        np.testing.assert_array_equal(a.is_anomaly, b.is_anomaly.numpy())
        fin = np.isfinite(a.risk)
        np.testing.assert_allclose(b.risk.numpy()[fin], a.risk[fin], rtol=1e-3, atol=1e-3)
        np.testing.assert_allclose(b.cusum.numpy(), a.cusum, rtol=1e-3, atol=1e-3)
