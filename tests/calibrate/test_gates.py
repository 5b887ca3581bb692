"""Envelope thresholds follow the paper's max + k sigma rule; target-FAR mode meets its target."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.calibrate import GateConfig, fit_calibration
from rapt.calibrate.stats import binomial_upper_bound


def _traces(rng, n=50, t=200, d=4, scale=1.0):
    return [(rng.gumbel(size=(t, d)) * scale, rng.normal(size=(t, d)), np.ones(t, bool)) for _ in range(n)]


def test_thresholds_are_max_plus_k_sigma(rng):
    traces = _traces(rng)
    cal = fit_calibration(traces, list("abcd"), GateConfig(mode="envelope", warmup_steps=0))
    s = np.concatenate([x[0] for x in traces])
    np.testing.assert_allclose(cal.local_thr, s.max(0) + 5 * s.std(0))
    m = s.mean(1)
    assert cal.global_thr == pytest.approx(m.max() + 3 * m.std())


def test_risk_is_one_at_the_threshold(rng):
    cal = fit_calibration(_traces(rng), list("abcd"), GateConfig(mode="envelope", warmup_steps=0))
    scores = np.tile(cal.local_base, (1, 1))
    scores[0, 2] = cal.local_thr[2]
    local, _, _ = cal.risks(scores, np.zeros((1, 4)))
    assert local[0, 2] == pytest.approx(1.0) and local[0, 0] == pytest.approx(0.0)


def test_constant_dimension_does_not_make_the_range_gate_explode(rng):
    traces = [(s, np.c_[o[:, :3], np.zeros(len(o))], v) for s, o, v in _traces(rng)]
    cal = fit_calibration(traces, list("abcd"), GateConfig(mode="envelope"))
    _, _, rng_risk = cal.risks(np.zeros((1, 4)), np.array([[0, 0, 0, 0.01]]))
    assert rng_risk[0, 3] < 1.0


def test_target_far_mode_meets_its_rate_on_new_nominal_episodes(rng):
    """Chosen on held-out episodes, the false-alarm rate on fresh ones stays near the target."""
    cfg = GateConfig(mode="target_far", target_far=0.05, warmup_steps=0, use_range=False)
    cal = fit_calibration(_traces(rng, n=200), list("abcd"), cfg, holdout=_traces(rng, n=400))
    assert cal.report["achieved_far"] <= 0.05
    fresh = _traces(rng, n=1000)
    far = np.mean([cal.episode_risk(*t).max() > 1.0 for t in fresh])
    assert 0.01 < far < 0.10
    assert cal.report["far_upper_bound"] >= cal.report["achieved_far"]


def test_too_few_episodes_for_the_rate_warns(rng):
    cfg = GateConfig(mode="target_far", target_far=0.005)
    cal = fit_calibration(_traces(rng, n=20), list("abcd"), cfg)
    assert "needs at least" in cal.report["warning"]


def test_binomial_upper_bound_rule_of_three():
    assert binomial_upper_bound(0, 1000) == pytest.approx(1 - 0.05 ** (1 / 1000), rel=1e-6)
    assert binomial_upper_bound(0, 1000) == pytest.approx(3 / 1000, rel=0.01)
    assert binomial_upper_bound(5, 100) > 0.05


def test_bad_config_names_the_field():
    from rapt.errors import ConfigError

    with pytest.raises(ConfigError, match="mode='strict'"):
        GateConfig(mode="strict")
