"""The shared baseline gate applies RAPT's global max + k sigma rule and RAPT's range gate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapt.baselines import ScoreGate
from rapt.calibrate import GateConfig, fit_calibration
from rapt.errors import DataError


def _calib(rng, n=20, t=100, d=3):
    scores = [rng.gumbel(size=t) for _ in range(n)]
    obs = [rng.normal(size=(t, d)) for _ in range(n)]
    return scores, obs


def test_threshold_is_max_plus_k_sigma_and_risk_is_zero_at_the_median(rng):
    scores, obs = _calib(rng)
    gate = ScoreGate.fit(scores, obs, hybrid=False, k=3.0, warmup_steps=5)
    s = np.concatenate([x[5:] for x in scores])
    assert gate.thr == pytest.approx(s.max() + 3 * s.std())
    assert gate.base == pytest.approx(np.median(s))
    r = gate.model_risk(np.array([0, 0, 0, 0, 0, gate.base, gate.thr]))
    assert r[5] == pytest.approx(0.0) and r[6] == pytest.approx(1.0)


def test_nominal_calibration_episodes_never_alarm_in_model_only_mode(rng):
    scores, obs = _calib(rng)
    gate = ScoreGate.fit(scores, obs, hybrid=False)
    assert max(gate.episode_risk(s, o).max() for s, o in zip(scores, obs)) <= 1.0


def test_range_gate_fires_on_an_out_of_range_observation_only_in_hybrid_mode(rng):
    scores, obs = _calib(rng)
    hybrid = ScoreGate.fit(scores, obs, hybrid=True)
    model_only = ScoreGate.fit(scores, obs, hybrid=False)
    s = np.full(50, np.median(np.concatenate(scores)))
    o = np.zeros((50, 3))
    o[30, 1] = 10.0  # far outside the nominal range of dimension 1
    assert hybrid.episode_risk(s, o)[30] > 1.0
    assert hybrid.episode_risk(s, o)[np.arange(50) != 30].max() < 1.0
    assert model_only.episode_risk(s, o).max() < 1.0


def test_range_bounds_are_exactly_rapts(rng):
    scores, obs = _calib(rng)
    obs[0][:, 2] = 0.25  # a dimension that is constant in one episode
    traces = [(np.zeros((len(o), 3)), o, np.ones(len(o), bool)) for o in obs]
    cal = fit_calibration(traces, ["a", "b", "c"], GateConfig(mode="envelope"))  # the paper rule the baselines share
    gate = ScoreGate.fit(scores, obs, hybrid=True)
    np.testing.assert_array_equal(gate.range_lo, cal.range_lo)
    np.testing.assert_array_equal(gate.range_hi, cal.range_hi)
    x = rng.normal(size=(10, 3)) * 3
    _, _, rapt_range = cal.risks(np.zeros((10, 3)), x)
    np.testing.assert_allclose(gate.range_risk(x), rapt_range.max(axis=1))


def test_a_constant_dimension_gets_the_minimum_range_width():
    obs = [np.zeros((20, 1))]
    gate = ScoreGate.fit([np.arange(20.0)], obs, hybrid=True, warmup_steps=0)
    assert gate.range_hi[0] - gate.range_lo[0] == pytest.approx(0.05 * 1.2)


def test_warm_up_steps_are_masked_and_left_out_of_calibration(rng):
    scores, obs = _calib(rng)
    spiked = [s.copy() for s in scores]
    for s in spiked:
        s[:5] = 1e6  # a recurrent model's first steps can be wild
    assert (
        ScoreGate.fit(spiked, obs, hybrid=False).thr == ScoreGate.fit(scores, obs, hybrid=False).thr
    )
    gate = ScoreGate.fit(scores, obs, hybrid=True)
    risk = gate.episode_risk(np.full(10, 1e6), np.zeros((10, 3)))
    assert (risk[:5] < 1.0).all() and (risk[5:] > 1.0).all()
    assert np.isneginf(gate.model_risk(np.zeros(10))[:5]).all()


def test_gate_round_trips_through_json(rng):
    scores, obs = _calib(rng)
    for hybrid in (False, True):
        gate = ScoreGate.fit(scores, obs, hybrid=hybrid)
        back = ScoreGate.from_dict(json.loads(json.dumps(gate.to_dict())))
        x = rng.normal(size=(30, 3)) * 2
        s = rng.gumbel(size=30) * 2
        np.testing.assert_array_equal(back.episode_risk(s, x), gate.episode_risk(s, x))


def test_gate_input_errors_say_what_is_missing(rng):
    scores, obs = _calib(rng)
    with pytest.raises(DataError, match="raw observations"):
        ScoreGate.fit(scores, None, hybrid=True)
    with pytest.raises(DataError, match="warm-up"):
        ScoreGate.fit([np.zeros(5)], None, hybrid=False)
    with pytest.raises(DataError, match="NaN"):
        ScoreGate.fit([np.r_[np.zeros(10), np.nan]], None, hybrid=False)
    gate = ScoreGate.fit(scores, obs, hybrid=True)
    with pytest.raises(DataError, match="raw observations"):
        gate.episode_risk(scores[0])
