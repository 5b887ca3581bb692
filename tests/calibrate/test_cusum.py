"""The CUSUM gate is Page's one-sided test: its average run length on white noise is the known one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rapt.calibrate.rule import RuleParams, RuleState, decide


def _params(k: float, h: float, d: int = 1) -> RuleParams:
    inf = np.full(d, np.inf)
    return RuleParams(
        local_base=np.zeros(d), local_den=np.full(d, 100.0), global_base=0.0, global_den=math.inf,
        range_centre=np.zeros(d), range_half=inf, cusum_ref=np.r_[np.full(d, k), 1e9], cusum_h=np.full(d + 1, h),
        warmup=0, k=1, n=1, latch=False,
    )  # fmt: skip


def _run_lengths(p: RuleParams, n: int, sigma: float, mean: float = 0.0, t_max: int = 20_000):
    rng = np.random.default_rng(0)
    state = RuleState.zeros(n, p)
    first = np.full(n, -1)
    valid, bad = np.ones(n, bool), np.zeros(n, bool)
    for t in range(t_max):
        # local risk = score / 100: scores with std 100 sigma give risk increments of std sigma
        scores = (mean + sigma * rng.standard_normal((n, 1))) * 100.0
        dec = decide(p, state, scores, np.zeros((n, 1)), valid, bad, np.full(n, t))
        hit = dec.alarm & (first < 0)
        first[hit] = t + 1
        if (first >= 0).all():
            break
    return first


def test_average_run_length_on_white_noise_matches_siegmunds_approximation():
    """k = 0.5 sigma, h = 4 sigma: Siegmund's ARL0 is 338 steps; the gate gives it within 10 %."""
    sigma, k, h = 0.05, 0.025, 0.2
    arl = float(_run_lengths(_params(k, h), 3000, sigma).mean())
    b, delta = h / sigma + 1.166, -k / sigma
    siegmund = (math.exp(-2 * delta * b) + 2 * delta * b - 1) / (2 * delta**2)
    assert arl == pytest.approx(siegmund, rel=0.10)


def test_a_persistent_small_shift_is_found_quickly_where_no_single_step_crosses():
    """A 1-sigma shift: no step's risk is near the single-step boundary, yet the CUSUM alarms."""
    sigma, k, h = 0.05, 0.025, 0.2
    rl = _run_lengths(_params(k, h), 500, sigma, mean=sigma)
    assert np.median(rl) < 20 and (rl > 0).all()


def test_spikes_cannot_fill_the_cusum_alone():
    """Increments are capped at the single-step boundary: one huge spike adds at most 1 - ref."""
    p = _params(0.0, 1.5)
    state = RuleState.zeros(1, p)
    ones = np.ones(1, bool)
    decide(p, state, np.array([[1e6]]), np.zeros((1, 1)), ones, ~ones, np.zeros(1, int))
    assert state.cusum[0, 0] == pytest.approx(1.0)
