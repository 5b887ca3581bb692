"""Guarded online adaptation: quiet deployment runs refine the adaptation, a run with evidence of
a fault leaves it frozen, and no refit makes a gate more sensitive than the simulation's."""

from __future__ import annotations

import pytest

pytest.importorskip("scipy")

from rapt.calibrate import GateConfig  # noqa: E402
from rapt.calibrate.online import OnlineAdaptation, OnlineConfig  # noqa: E402
from rapt.errors import ConfigError, DataError  # noqa: E402


@pytest.fixture(scope="module")
def setup(dynamics_ckpt):
    from rapt.data.synthetic import generate_oscillators
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.monitor.scorer import Scorer

    sim = generate_oscillators(100, 10.0, seed=21)
    ckpt, cal = calibrate_checkpoint(dynamics_ckpt, sim, GateConfig(target_per_hour=1.0))
    scorer = Scorer(ckpt)
    deploy = scorer.score_episodes(generate_oscillators(30, 10.0, seed=22))
    later = generate_oscillators(12, 10.0, seed=23)
    faulted = later.select(range(1))
    obs = faulted.obs[0].copy()
    obs[250:, 0] += 3.0 * obs[:, 0].std()  # a bias on one channel from the middle of the run
    faulted.obs = [obs]
    return cal, deploy, scorer.score_episodes(later), scorer.score_episodes(faulted)[0], ckpt


def test_quiet_runs_are_taken_and_refitted_and_a_run_with_evidence_is_refused(setup):
    cal, deploy, later, faulted, _ = setup
    online = OnlineAdaptation(cal, deploy, OnlineConfig(refit_every=5), dt=0.02)
    first = online.calibration
    assert not online.quiet(first.stream([faulted])[0])
    assert online.offer(faulted) is False and online.refused == 1
    assert online.calibration is first  # frozen: nothing learned from the faulted run
    taken = [online.offer(t) for t in later]
    assert sum(taken) >= 10 and online.accepted == sum(taken)
    assert online.refits == sum(taken) // 5 and online.calibration is not first
    # the calibration in force was refitted on the first minutes and the runs taken until then
    assert online.summary()["minutes"] == pytest.approx((30 + 5 * online.refits) * 10.0 / 60.0)


def test_a_refit_never_makes_a_gate_more_sensitive_than_the_simulation(setup):
    cal, deploy, later, _, _ = setup
    online = OnlineAdaptation(cal, deploy, OnlineConfig(refit_every=1), dt=0.02)
    for t in later:
        online.offer(t)
    new = online.calibration
    assert online.refits >= 10
    assert (new.local_thr - new.local_base >= cal.local_thr - cal.local_base - 1e-9).all()
    assert new.global_thr - new.global_base >= cal.global_thr - cal.global_base - 1e-9


def test_online_settings_and_inputs_name_the_fix(setup):
    cal, _, _, _, _ = setup
    with pytest.raises(ConfigError, match="max_cusum"):
        OnlineConfig(max_cusum=1.5)
    with pytest.raises(ConfigError, match="refit_every"):
        OnlineConfig(refit_every=0)
    with pytest.raises(DataError, match="first minutes"):
        OnlineAdaptation(cal, [])


def test_the_protocol_b_online_row_scores_every_run_once_and_takes_mostly_nominal_ones(setup):
    """``rapt bench false-alarms``: each deployment run is scored by the calibration in force
    when it ran, then offered; faulted runs with evidence stay out."""
    from rapt.bench.false_alarms import protocol_b_online
    from rapt.data.synthetic import generate_oscillators
    from rapt.monitor.scorer import Scorer

    ckpt = setup[4]
    scorer = Scorer(ckpt)
    nominal = generate_oscillators(20, 10.0, seed=33)
    faulted = generate_oscillators(20, 10.0, "all", seed=34)
    sets = {"nominal": (nominal, scorer.score_episodes(nominal)),
            "faulted": (faulted, scorer.score_episodes(faulted))}  # fmt: skip
    row = protocol_b_online(ckpt, generate_oscillators(20, 10.0, seed=32), sets,
                            OnlineConfig(refit_every=3))  # fmt: skip
    o = row["online"]
    assert o["accepted_nominal"] + o["accepted_faulted"] + o["refused_runs"] == 40
    assert o["accepted_faulted"] < o["accepted_nominal"]
    assert o["refits"] == (o["accepted_nominal"] + o["accepted_faulted"]) // 3
    assert row["nominal"]["nominal_hours"] == pytest.approx(20 * 10.0 / 3600.0)
    assert row["faulted"]["faulted"] == 20 and row["faulted"]["caught_after_onset"] > 0.5
