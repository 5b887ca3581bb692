"""The false-alarm benchmark splits out alarms that come just before a nominal run falls."""

from __future__ import annotations

import numpy as np
import pytest

from rapt.bench.false_alarms import FALL_WINDOW_S, with_falls
from rapt.calibrate.gates import GateConfig
from rapt.data import Episodes


def _risk(n: int, *alarms: tuple[int, int]) -> dict[str, np.ndarray]:
    r = np.zeros(n)
    for a, b in alarms:
        r[a:b] = 2.0
    return {"risk": r}


def test_an_alarm_before_a_fall_is_split_out_and_the_others_still_count():
    dt, n = 0.02, 1000
    window = int(FALL_WINDOW_S / dt)
    eps = Episodes([np.zeros((n, 1), np.float32)] * 3, ["x"], dt=dt, meta=[
        {"fell": True, "fall_step": 900},  # alarms at 100 (early) and 900 - window + 10 (before)
        {},                                # stood: one alarm
        {"fell": True, "fall_step": 500},  # fell with no alarm
    ])  # fmt: skip
    streams = [_risk(n, (100, 105), (900 - window + 10, 900)), _risk(n, (300, 310)), _risk(n)]
    out = with_falls({"kept": 1}, streams, eps, GateConfig())
    assert out["kept"] == 1
    assert out["nominal_falls"] == 2
    assert out["alarms_before_fall"] == 1
    assert out["standing_false_alarm_events"] == 2
    hours = 3 * n * dt / 3600.0
    assert out["standing_false_alarms_per_hour"] == pytest.approx(2 / hours)
    assert out["standing_false_alarms_per_hour_upper"] > out["standing_false_alarms_per_hour"]
