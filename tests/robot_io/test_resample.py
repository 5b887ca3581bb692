"""Resampling to the monitor clock: zero-order hold, gaps split segments and are reported."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.errors import DataError
from rapt.robot_io.extract import Stream
from rapt.robot_io.mapping import mapping_from_dict
from rapt.robot_io.resample import resample

MS = 1_000_000


def _mapping(**top):
    return mapping_from_dict(
        {
            **top,
            "observation": [
                {"names": ["fast"], "topic": "/fast", "field": "v"},
                {"names": ["slow"], "topic": "/slow", "field": "v"},
                {"names": ["slow_prev"], "topic": "/slow", "field": "v", "lag": 1},
            ],
        }
    )


def _streams(m, fast_t, slow_t):
    vals = lambda t: (np.asarray(t, np.float64) / MS)[:, None]  # noqa: E731 - value = its time in ms
    return [
        Stream(m.observation[0], np.asarray(fast_t, np.int64), vals(fast_t)),
        Stream(m.observation[1], np.asarray(slow_t, np.int64), vals(slow_t)),
        Stream(m.observation[2], np.asarray(slow_t, np.int64), vals(slow_t)),
    ]


def test_mixed_rates_take_the_latest_message():
    """A 500 Hz and a 50 Hz (jittered) stream at 50 Hz: each value is the latest at or before the tick."""
    m = _mapping(min_segment_steps=2)
    fast = np.arange(0, 2000 * MS, 2 * MS)
    slow = np.arange(0, 2000 * MS, 20 * MS) + np.random.default_rng(0).integers(0, 3 * MS, 100)
    slow[0] = 0
    r = resample(_streams(m, fast, slow), m, 0.02)
    assert not r.gaps and len(r.tick_ns) == 1
    ticks, obs = r.tick_ns[0], r.episodes.obs[0]
    for col, times in ((0, fast), (1, slow)):
        expect = times[np.searchsorted(times, ticks, side="right") - 1] / MS
        np.testing.assert_array_equal(obs[:, col], expect.astype(np.float32))
    np.testing.assert_array_equal(obs[1:, 2], obs[:-1, 1])  # lag 1: the previous tick's value
    assert obs[0, 2] == 0.0


def test_gap_splits_segments_and_is_reported():
    """300 ms of silence on one topic: no tick inside it is scored, two segments, the topic named."""
    m = _mapping(min_segment_steps=5)
    fast = np.arange(0, 2000 * MS, 2 * MS)
    slow = np.arange(0, 2000 * MS, 20 * MS)
    slow = slow[(slow <= 800 * MS) | (slow >= 1100 * MS)]
    r = resample(_streams(m, fast, slow), m, 0.02)
    assert len(r.tick_ns) == 2 and len(r.gaps) == 1
    g = r.gaps[0]
    assert g.sources == ["/slow"]
    assert g.start_s == pytest.approx(0.82) and g.end_s == pytest.approx(1.1)
    for ticks, obs in zip(r.tick_ns, r.episodes.obs, strict=True):
        assert not ((ticks > 800 * MS) & (ticks < 1100 * MS)).any()
        # nothing invented: the slow value is never older than one message period
        assert np.all(ticks / MS - obs[:, 1] < 20)
    assert r.episodes.obs[1][0, 2] == 0.0  # the lag restarts after the gap (the monitor resets)
    assert r.summary()["gap_seconds"] == pytest.approx(0.28)


def test_max_gap_is_configurable_and_short_segments_are_dropped():
    """With max_gap_ms above the silence there is no gap; too-short runs are dropped and counted."""
    fast = np.arange(0, 1000 * MS, 2 * MS)
    slow = np.concatenate(
        [np.arange(0, 100 * MS, 20 * MS), np.arange(300 * MS, 1000 * MS, 20 * MS)]
    )
    m = _mapping(max_gap_ms=250)
    assert not resample(_streams(m, fast, slow), m, 0.02).gaps
    m = _mapping(min_segment_steps=10)
    r = resample(_streams(m, fast, slow), m, 0.02)
    assert r.dropped_short == 1 and len(r.tick_ns) == 1


def test_no_usable_segment_says_why():
    m = _mapping(min_segment_steps=10)
    with pytest.raises(DataError, match="no run of at least 10 steps"):
        resample(
            _streams(m, np.arange(0, 100 * MS, 2 * MS), np.arange(0, 100 * MS, 20 * MS)), m, 0.02
        )


def test_end_of_log_after_one_source_stops_is_not_a_gap():
    """/slow stops at 1.5 s and /fast goes on to 2 s: no gap, a 0.5 s unscored tail named."""
    m = _mapping(min_segment_steps=5)
    fast = np.arange(0, 2000 * MS, 2 * MS)
    slow = np.arange(0, 1500 * MS + 1, 20 * MS)
    r = resample(_streams(m, fast, slow), m, 0.02)
    assert not r.gaps and len(r.tick_ns) == 1
    assert r.unscored_tail_s == pytest.approx(0.498, abs=0.021) and r.ended_first == "/slow"
    assert r.summary()["gap_seconds"] == 0.0


def test_window_and_per_source_repeats_are_reported():
    """start/end cut the ticks (seconds from the first message); a 25 Hz source repeats 1/2."""
    m = _mapping(min_segment_steps=5)
    fast = np.arange(0, 2000 * MS, 2 * MS)
    slow = np.arange(0, 2000 * MS, 40 * MS)
    r = resample(_streams(m, fast, slow), mapping_from_dict({**_dict(), "max_gap_ms": 60}), 0.02,
                 start_s=0.5, end_s=1.5)  # fmt: skip
    assert r.seconds(r.tick_ns[0][0]) == pytest.approx(0.5)
    assert r.seconds(r.tick_ns[0][-1]) == pytest.approx(1.5)
    by_topic = {u["topic"]: u for u in r.sources.values()}
    assert by_topic["/slow"]["duplicated_fraction"] == pytest.approx(0.5, abs=0.03)
    assert by_topic["/fast"]["dropped_fraction"] == pytest.approx(0.9, abs=0.01)
    with pytest.raises(DataError, match="--start 1.5 s is not before --end 1 s"):
        resample(_streams(m, fast, slow), m, 0.02, start_s=1.5, end_s=1.0)


def _dict():
    return {
        "observation": [
            {"names": ["fast"], "topic": "/fast", "field": "v"},
            {"names": ["slow"], "topic": "/slow", "field": "v"},
            {"names": ["slow_prev"], "topic": "/slow", "field": "v", "lag": 1},
        ]
    }


def test_gap_report_lists_the_first_gaps_and_counts_the_rest():
    """14 gaps: the report prints 10 and says "... and 4 more", with the clock used."""
    from rich.console import Console

    from rapt.cli.robot import print_log_report

    m = _mapping(min_segment_steps=2)
    fast = np.arange(0, 3000 * MS, 2 * MS)
    slow = np.arange(0, 3000 * MS, 20 * MS)
    slow = slow[(slow // MS) % 200 < 100]  # silent for 100 ms of every 200 ms
    r = resample(_streams(m, fast, slow), m, 0.02)
    assert len(r.gaps) == 14  # the 15th silence is the end of the log, not a gap
    con = Console(record=True, width=200)
    print_log_report(r, console=con)
    text = con.export_text()
    assert text.count("  gap ") == 10 and "... and 4 more gap(s)" in text
    # these streams carry no header stamps: no hint to try them
    assert "/slow log" in text and "try 'clock" not in text
