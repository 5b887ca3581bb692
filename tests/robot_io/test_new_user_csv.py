"""What a new user hits on a real CSV log: time columns, CSV mappings, readable output."""

from __future__ import annotations

import pytest

from rapt._text import duration


@pytest.mark.parametrize(
    "seconds, text",
    [(0.02, "0.02 s"), (2.0, "2 s"), (2.5, "2.5 s"), (45.2, "45 s"), (1.8 * 60, "1.8 min"),
     (0.03 * 60, "1.8 s"), (4 * 3600, "4.0 h")],
)  # fmt: skip
def test_short_durations_read_in_seconds_not_zero_minutes(seconds, text):
    assert duration(seconds) == text
