"""StalenessGuard: frozen channels and non-advancing timestamps are flagged, nominal data is not."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rapt.data import Episodes
from rapt.errors import ConfigError, NotFittedError
from rapt.monitor.staleness import StalenessGuard, longest_unchanged_run


def _held(values, repeats):
    return np.repeat(np.asarray(values, np.float32), repeats)


def test_longest_unchanged_run_counts_repeats_per_channel():
    """A value held for k steps is a run of k-1 unchanged steps; a constant channel is 'whole'."""
    x = np.stack([_held([1, 2, 3], [4, 1, 2]), np.zeros(7), np.arange(7)], axis=1)
    runs, whole = longest_unchanged_run(x)
    assert runs.tolist() == [3, 6, 0]
    assert whole.tolist() == [False, True, False]


def test_nominal_calibration_data_is_never_flagged(tiny_episodes):
    """Streaming the calibration episodes themselves raises no staleness reason."""
    guard = StalenessGuard().fit(tiny_episodes)
    for ep in tiny_episodes:
        guard.reset()
        for t in range(ep.length):
            assert guard.step(ep.obs[t], timestamp=t * tiny_episodes.dt) is None


def test_frozen_channel_is_flagged_after_its_calibrated_maximum(tiny_episodes):
    """Holding one channel at its last value is flagged once past the limit, naming the channel."""
    guard = StalenessGuard(margin=1.5, extra_steps=2).fit(tiny_episodes)
    ep = tiny_episodes[0]
    j = 3
    limit = int(guard.limit_[j])
    assert limit < ep.length - 20
    obs = ep.obs.copy()
    obs[10:, j] = obs[10, j]
    first = None
    for t in range(ep.length):
        reason = guard.step(obs[t])
        if reason is not None and first is None:
            first = t
            assert repr(tiny_episodes.dim_names[j]) in reason and "frozen" in reason
    assert first == 10 + limit + 1
    assert guard.frozen[j] and guard.frozen.sum() == 1


def test_channel_constant_in_calibration_is_exempt():
    """A channel constant through a whole calibration episode is never flagged."""
    t = np.arange(50, dtype=np.float32)
    eps = Episodes(obs=[np.stack([np.sin(t), np.zeros(50)], 1)], dim_names=["s", "c"])
    guard = StalenessGuard().fit(eps)
    assert guard.exempt_.tolist() == [False, True]
    for k in range(500):
        assert guard.step([np.sin(k * 0.3), 0.0]) is None


def test_timestamp_that_does_not_advance_is_flagged():
    """Equal or earlier timestamps, and non-finite ones, give a 'stale input' reason."""
    eps = Episodes(obs=[np.random.default_rng(0).normal(size=(20, 2))], dim_names=["a", "b"])
    guard = StalenessGuard().fit(eps)
    rng = np.random.default_rng(1)
    assert guard.step(rng.normal(size=2), 0.00) is None
    assert guard.step(rng.normal(size=2), 0.02) is None
    assert "did not advance" in guard.step(rng.normal(size=2), 0.02)
    assert "did not advance" in guard.step(rng.normal(size=2), 0.01)
    assert guard.step(rng.normal(size=2), 0.03) is None  # recovers after a clock jump
    assert "not finite" in guard.step(rng.normal(size=2), float("nan"))
    assert "not a number" in guard.step(rng.normal(size=2), "soon")
    guard.reset()
    assert guard.step(rng.normal(size=2), 0.0) is None  # a new episode may restart the clock


@pytest.mark.parametrize("bad", [None, "x", [1.0], [np.nan, 1.0], [np.inf, 0.0], {"a": 1}])
def test_bad_observations_never_raise_and_keep_the_counters(bad):
    """Wrong shapes, NaN/Inf and non-numbers are skipped without touching the run counters."""
    eps = Episodes(obs=[np.tile([[0.0, 1.0], [0.0, 2.0]], (5, 1))], dim_names=["a", "b"])
    guard = StalenessGuard(margin=1.0, extra_steps=0).fit(eps)
    assert guard.limit_.tolist()[1] == 0
    guard.step([0.0, 5.0])
    assert guard.step(bad) is None
    assert guard.step([0.0, 5.0]) is not None  # the repeat still counts against the last good obs


def test_round_trip_through_json_gives_identical_decisions(tiny_episodes):
    """from_dict(to_dict()) after a JSON round trip flags the same steps with the same reasons."""
    a = StalenessGuard(margin=2.0, extra_steps=1).fit(tiny_episodes)
    b = StalenessGuard.from_dict(json.loads(json.dumps(a.to_dict())))
    obs = tiny_episodes[1].obs.copy()
    obs[30:, 0] = obs[30, 0]
    assert [a.step(o) for o in obs] == [b.step(o) for o in obs]
    np.testing.assert_array_equal(a.limit_, b.limit_)


def test_errors_name_the_problem():
    """Unfitted use, bad config values and corrupt dicts raise the documented errors."""
    with pytest.raises(NotFittedError, match="call fit"):
        StalenessGuard().step([0.0])
    with pytest.raises(ConfigError, match="margin"):
        StalenessGuard(margin=0.5)
    with pytest.raises(ConfigError, match="version"):
        StalenessGuard.from_dict({"version": 99})
    with pytest.raises(ConfigError, match="one entry per dim_name"):
        StalenessGuard.from_dict(
            {
                "version": 1,
                "margin": 1.5,
                "extra_steps": 2,
                "atol": 0.0,
                "dim_names": ["a"],
                "max_run": [1, 2],
                "exempt": [False],
            }
        )


def test_detects_the_synthetic_frozen_sensor_fault_without_false_alarms():
    """Fit on nominal oscillators: every 'freeze' episode is flagged after onset, nominal never."""
    from rapt.data.synthetic import generate_oscillators

    guard = StalenessGuard().fit(generate_oscillators(20, 4.0, seed=21))
    nominal = generate_oscillators(10, 4.0, seed=22)
    frozen = generate_oscillators(10, 4.0, "freeze", seed=23)

    def first_flag(ep):
        guard.reset()
        return next((t for t in range(ep.length) if guard.step(ep.obs[t]) is not None), None)

    assert [first_flag(ep) for ep in nominal] == [None] * len(nominal)
    for ep in frozen:
        t = first_flag(ep)
        assert t is not None and ep.onset <= t <= ep.onset + int(guard.limit_.max()) + 1


def test_flags_of_a_whole_episode_match_streaming_it_step_by_step():
    """guard.flags(obs) is the streamed guard from a reset: frozen steps after onset, none before."""
    from rapt.data.synthetic import generate_oscillators

    guard = StalenessGuard().fit(generate_oscillators(20, 4.0, seed=21))
    ep = generate_oscillators(3, 4.0, "freeze", seed=23)[0]
    guard.reset()
    streamed = np.array([guard.step(x) is not None for x in ep.obs])
    flags = guard.flags(ep.obs)
    np.testing.assert_array_equal(flags, streamed)
    assert flags.any() and not flags[: ep.onset].any()


def test_the_compiled_guard_flags_the_same_steps_as_the_numpy_reference():
    """The fused backend's guard (numba) against the numpy one, on noisy and steady (rounded)
    channels, frozen singly and all at once, across resets."""
    pytest.importorskip("numba")
    from rapt.data.synthetic import generate_oscillators

    def rounded(eps):
        for o in eps.obs:
            o[:, :3] = np.round(o[:, :3], 1)  # steady: quantised, recurring levels
        return eps

    fit = rounded(generate_oscillators(20, 4.0, seed=21))
    ref = StalenessGuard().fit(fit)
    fast = StalenessGuard().fit(fit)
    fast.use_kernel()
    assert ref.noisy_[:3].sum() == 0 and ref.noisy_[3:].any()
    cases = rounded(generate_oscillators(6, 4.0, "freeze", seed=23))
    cases.obs[0][80:, 1] = cases.obs[0][80, 1]  # one steady channel stuck while the rest move
    cases.obs[1][60:] = cases.obs[1][60]  # everything frozen
    flagged = 0
    for o in cases.obs:
        a, b = ref.flags(o), fast.flags(o)
        np.testing.assert_array_equal(a, b)
        flagged += int(a.sum())
    assert flagged > 0


def test_a_guard_for_several_streams_refuses_the_single_stream_calls(tiny_episodes):
    """step() and use_kernel() stream one robot: on a for_streams(n) guard they say so."""
    guard = StalenessGuard().fit(tiny_episodes).for_streams(2)
    with pytest.raises(ConfigError, match="step_batch"):
        guard.step(tiny_episodes.obs[0][0])
    with pytest.raises(ConfigError, match="one robot"):
        guard.use_kernel()
