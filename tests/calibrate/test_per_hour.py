"""The per-hour operating point: promised rates hold on fresh nominal data, faults still alarm,
and deployment adaptation stops a noisier sensor from alarming."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from rapt.calibrate import GateConfig, fit_calibration  # noqa: E402
from rapt.calibrate.alarms import count_events  # noqa: E402

DT = 0.02


def _nominal(rng, n, t=1000, d=6):
    """Correlated heavy-ish tailed scores (a common factor plus per-dimension noise)."""
    out = []
    for _ in range(n):
        common = rng.gamma(2.0, 0.5, (t, 1))
        s = common + rng.gamma(2.0, 1.0, (t, d))
        out.append((s, rng.normal(size=(t, d)), np.ones(t, bool)))
    return out


def _events_per_hour(cal, traces):
    streams = cal.stream(traces)
    gap = int(cal.config.event_gap_s / DT)
    hours = sum(len(r["risk"]) for r in streams) * DT / 3600
    return sum(count_events(r["risk"] > 1.0, gap) for r in streams) / hours


def test_the_promised_rate_holds_on_fresh_nominal_hours():
    """Calibrated for 20 alarms/h on 1.4 h, 8 fresh hours give a rate within a factor 2 of it and
    under the reported 95 % bound's reach; dimensions and correlation are accounted for."""
    rng = np.random.default_rng(1)
    cfg = GateConfig(target_per_hour=20.0, warmup_steps=0, use_range=False)
    cal = fit_calibration(_nominal(rng, 250), [f"d{i}" for i in range(6)], cfg,
                          holdout=_nominal(rng, 100), dt=DT)  # fmt: skip
    rate = _events_per_hour(cal, _nominal(rng, 1440))
    assert 20.0 / 2.5 < rate < 20.0 * 2.0
    assert cal.report["per_hour_upper_bound"] >= cal.report["achieved_per_hour"]
    rows = cal.report["tail_validation"]
    assert all(r["observed"] <= 3 * r["predicted"] + 5 for r in rows)  # the tail model holds


def test_a_persistent_shift_too_small_for_any_single_step_is_caught_by_the_cusum():
    rng = np.random.default_rng(2)
    cal = fit_calibration(_nominal(rng, 200), [f"d{i}" for i in range(6)],
                          GateConfig(target_per_hour=0.1, warmup_steps=0, use_range=False),
                          holdout=_nominal(rng, 50), dt=DT)  # fmt: skip
    faulted = _nominal(rng, 30)
    for s, _, _ in faulted:
        s[500:, 2] += 1.5  # about one standard deviation of that dimension
    streams = cal.stream(faulted)
    caught = [bool((r["risk"][500:] > 1).any()) for r in streams]
    assert np.mean(caught) >= 0.9
    by = [max(("local", "global", "range", "cusum"), key=lambda g: r[g][500:].max()) for r in streams]
    assert by.count("cusum") >= 0.8 * len(by)


def test_non_finite_calibration_episodes_are_skipped_and_counted():
    rng = np.random.default_rng(3)
    traces = _nominal(rng, 60)
    traces[3][0][10, 1] = np.nan
    cal = fit_calibration(traces, [f"d{i}" for i in range(6)], GateConfig(warmup_steps=0), dt=DT)
    assert cal.report["skipped_non_finite_episodes"] == 1


def test_short_calibration_data_warns_with_the_amount_needed():
    rng = np.random.default_rng(4)
    cal = fit_calibration(_nominal(rng, 10), [f"d{i}" for i in range(6)], GateConfig(), dt=DT)
    assert "hours of held-out nominal" in cal.report["warning"]


def test_adaptation_stops_a_noisier_deployment_from_alarming(dynamics_ckpt, nominal_calib):
    """Sensor noise doubled on the robot: the simulation calibration alarms many times an hour;
    after adapting on 10 minutes of deployment data, fresh deployment data stays within bound."""
    from rapt.data.synthetic import generate_oscillators
    from rapt.monitor.calibrate import adapt_checkpoint, calibrate_checkpoint
    from rapt.monitor.scorer import Scorer

    def noisy(eps, seed):
        r = np.random.default_rng(seed)
        sd = 0.05 * np.concatenate(eps.obs).std(axis=0)
        eps.obs = [o + (r.normal(size=o.shape) * sd).astype(np.float32) for o in eps.obs]
        return eps

    sim = generate_oscillators(200, 10.0, seed=11)
    ckpt, _ = calibrate_checkpoint(dynamics_ckpt, sim, GateConfig(target_per_hour=1.0))
    fresh = noisy(generate_oscillators(120, 10.0, seed=13), 2)  # 20 minutes
    before = _events_per_hour(ckpt.require_calibration(), Scorer(ckpt).score_episodes(fresh))
    adapted, cal = adapt_checkpoint(ckpt, noisy(generate_oscillators(60, 10.0, seed=12), 1))
    assert cal.report["adaptation"]["inflated_dims"] > 0
    after = _events_per_hour(adapted.require_calibration(), Scorer(adapted).score_episodes(fresh))
    assert before > 5.0  # promised 1/h
    assert after <= max(3.0, cal.report["per_hour_upper_bound"]) and after < before / 3


def test_a_deployment_run_that_ends_in_a_fall_does_not_blunt_the_adaptation(dynamics_ckpt,
                                                                          nominal_calib):
    """Minutes of deployment runs with one that fell (its last seconds far off nominal): the run
    is left out and counted, so the adapted gates are those of the runs that stayed up."""
    from rapt.data import Episodes
    from rapt.data.synthetic import generate_oscillators
    from rapt.monitor.calibrate import adapt_checkpoint, calibrate_checkpoint

    ckpt, _ = calibrate_checkpoint(dynamics_ckpt, nominal_calib, GateConfig(target_per_hour=1.0))
    runs = generate_oscillators(30, 10.0, seed=12)
    obs = runs.obs[0].copy()
    obs[-150:] += np.random.default_rng(0).normal(0.0, 5.0, obs[-150:].shape).astype(np.float32)
    fall = Episodes([obs], runs.dim_names, [runs.actions[0]], runs.action_names, runs.dt,
                    meta=[{"fell": True, "fall_step": len(obs) - 1}])  # fmt: skip
    _, clean = adapt_checkpoint(ckpt, runs)
    _, with_fall = adapt_checkpoint(ckpt, Episodes.concat([runs, fall]))
    assert with_fall.report.dropped_anomalous == 1
    np.testing.assert_allclose(with_fall.local_thr, clean.local_thr)
    fall.meta = [{}]  # the same run, not recorded as a fall, stretches the adapted gates
    _, unmarked = adapt_checkpoint(ckpt, Episodes.concat([runs, fall]))
    assert unmarked.report["adaptation"]["max_inflation"] > clean.report["adaptation"]["max_inflation"]
