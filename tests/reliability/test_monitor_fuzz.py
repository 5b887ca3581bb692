"""Monitor.step never raises, flags bad input as data quality, and bad input leaves no trace."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from rapt.calibrate import Calibration
from rapt.monitor import BatchMonitor, Monitor, Scorer
from rapt.monitor.verdict import Verdict

FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True
)


def fresh(ckpt) -> Monitor:
    return Monitor(BatchMonitor(Scorer(ckpt), Calibration.from_dict(ckpt.calibration)))


FLOAT_DTYPES = (np.float64, np.float32, np.float16)
INT_DTYPES = (np.int64, np.int8, np.uint8, np.bool_)


def float_elements(dtype) -> st.SearchStrategy[float]:
    """Any value ``dtype`` can hold, plus NaN, +-Inf, its largest magnitudes and 0.

    Matched to the dtype (hypothesis refuses elements the array cannot represent exactly), without
    subnormals (numpy may flush them to zero). Values beyond float32, which the monitor must flag
    as out of its numeric range, come in float64 arrays (1e300).
    """
    dt = np.dtype(dtype)
    big = float(np.finfo(dt).max)
    special = [np.nan, np.inf, -np.inf, big, -big, 0.0] + ([1e300, -1e300] if dt == np.float64 else [])
    native = hnp.from_dtype(dt, allow_nan=True, allow_infinity=True, allow_subnormal=False)
    return st.one_of(native, st.sampled_from(special))


def numeric_arrays(width: int):
    """Arrays near the right shape, any dtype, with NaN/Inf/huge values mixed in."""
    shapes = st.one_of(
        st.just((width,)),
        st.just((1, width)),
        st.just((width + 1,)),
        st.just((width - 1,)),
        st.just((width, 1)),
        st.just((0,)),
        st.just(()),
        hnp.array_shapes(max_dims=3, min_side=0, max_side=4),
    )
    floats = [hnp.arrays(dt, shapes, elements=float_elements(dt)) for dt in FLOAT_DTYPES]
    ints = [hnp.arrays(dt, shapes) for dt in INT_DTYPES]
    return st.one_of(*floats, *ints)


def anything(width: int):
    """Whatever a broken driver might hand the monitor."""
    return st.one_of(
        st.none(),
        st.text(max_size=5),
        st.binary(max_size=5),
        st.integers(),
        st.floats(),
        st.lists(
            st.one_of(st.floats(), st.integers(-10, 10), st.text(max_size=2), st.none()),
            max_size=width + 2,
        ),
        st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
        st.just(object()),
        st.just([[1.0] * width, [2.0] * width]),
        st.lists(st.integers(-(10**400), 10**400), min_size=width, max_size=width),
        numeric_arrays(width),
    )


def is_bad(x, width: int) -> bool:
    """Input the monitor cannot score: not numeric, not (D,) / (1, D), or not finite in float32."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            arr = np.asarray(x, dtype=np.float32)
    except (TypeError, ValueError, OverflowError):
        return True
    return arr.shape not in ((width,), (1, width)) or not np.isfinite(arr).all()


def check_bad_step_leaves_no_trace(ckpt, episode, bad):
    """Step k is replaced by bad input; the following steps equal an untouched monitor's."""
    k, n = 6, 10
    acts = episode.actions
    ref, mon = fresh(ckpt), fresh(ckpt)
    expected = [ref.step(episode.obs[t], None if acts is None else acts[t]) for t in range(n)]
    for t in range(k):
        mon.step(episode.obs[t], None if acts is None else acts[t])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy may warn about the garbage; it must not raise
        v = mon.step(bad, None if acts is None else acts[k])
    assert isinstance(v, Verdict)
    assert v.is_anomaly and v.data_quality and v.gate == "data_quality" and v.t == k
    for t in range(k, n):  # the bad step is skipped: step k is scored as if it never happened
        got = mon.step(episode.obs[t], None if acts is None else acts[t])
        np.testing.assert_array_equal(got.scores, expected[t].scores)
        assert got.t == expected[t].t and got.risk == expected[t].risk


@FUZZ
@given(data=st.data())
def test_step_never_raises_and_flags_bad_input(tiny_ckpt, tiny_episodes, data):
    """Any object passed as obs gives a Verdict; unscorable input is a data-quality anomaly."""
    width = tiny_episodes.obs_dim
    x = data.draw(anything(width), label="obs")
    mon = fresh(tiny_ckpt)
    mon.step(tiny_episodes[0].obs[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        v = mon.step(x)
    assert isinstance(v, Verdict) and isinstance(v.risk, float)
    if is_bad(x, width):
        assert v.is_anomaly and v.data_quality, f"bad input {x!r} was not flagged"


@FUZZ
@given(data=st.data())
def test_bad_obs_leaves_the_state_untouched(tiny_ckpt, tiny_episodes, data):
    """After any unscorable obs the next good steps score exactly as on an untouched monitor."""
    width = tiny_episodes.obs_dim
    bad = data.draw(anything(width).filter(lambda x: is_bad(x, width)), label="obs")
    check_bad_step_leaves_no_trace(tiny_ckpt, tiny_episodes[0], bad)


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_bad_action_is_flagged_and_leaves_the_state_untouched(tiny_dyn_ckpt, tiny_episodes, data):
    """Forward dynamics: a missing or unscorable action is flagged and the stream continues."""
    width = tiny_episodes.action_dim
    ep = tiny_episodes[0]
    bad = data.draw(
        st.one_of(st.none(), anything(width).filter(lambda a: is_bad(a, width))), label="action"
    )
    mon = fresh(tiny_dyn_ckpt)
    v = mon.step(ep.obs[0], bad)
    assert (
        v.is_anomaly
        and v.data_quality
        and ("action" in v.data_quality or "monitor" in v.data_quality)
    )

    ref, mon = fresh(tiny_dyn_ckpt), fresh(tiny_dyn_ckpt)
    expected = [ref.step(ep.obs[t], ep.actions[t]) for t in range(10)]
    for t in range(6):
        mon.step(ep.obs[t], ep.actions[t])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert mon.step(ep.obs[6], bad).data_quality
    for t in range(6, 10):
        np.testing.assert_array_equal(mon.step(ep.obs[t], ep.actions[t]).scores, expected[t].scores)


@pytest.mark.parametrize("value", [1e6, 1e20, -1e30])
def test_huge_finite_obs_is_an_anomaly(tiny_ckpt, tiny_episodes, value):
    """A finite but absurd value is far outside the calibrated range: flagged, risk not NaN."""
    mon = fresh(tiny_ckpt)
    ep = tiny_episodes[0]
    for t in range(5):
        mon.step(ep.obs[t])
    obs = ep.obs[5].copy()
    obs[2] = value
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        v = mon.step(obs)
    assert v.is_anomaly and not np.isnan(v.risk)


@pytest.mark.parametrize("value", [3e38, -1e38])
def test_near_float32_max_obs_is_flagged_and_does_not_poison_the_stream(
    tiny_ckpt, tiny_episodes, value
):
    """An obs near float32's maximum is an anomaly and later good steps are still scored."""
    mon = fresh(tiny_ckpt)
    ep = tiny_episodes[0]
    for t in range(5):
        mon.step(ep.obs[t])
    obs = np.full_like(ep.obs[5], value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        v = mon.step(obs)
        after = mon.step(ep.obs[6])
    assert v.is_anomaly and not np.isnan(v.risk) and "numeric range" in v.data_quality
    assert np.isfinite(after.scores).all() and not np.isnan(after.risk)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
def test_one_bad_channel_is_flagged_with_its_kind(tiny_ckpt, tiny_episodes, bad):
    """A single NaN/Inf channel names the kind and the index in data_quality."""
    obs = tiny_episodes[0].obs[0].copy()
    obs[3] = bad
    v = fresh(tiny_ckpt).step(obs)
    assert v.is_anomaly and ("NaN" if np.isnan(bad) else "Inf") in v.data_quality
    assert "first index 3" in v.data_quality
