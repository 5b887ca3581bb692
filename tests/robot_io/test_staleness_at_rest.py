"""The staleness guard on a robot at rest: sensor noise is not a frozen sensor."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rapt.data import Episodes
from rapt.monitor.staleness import StalenessGuard


def _robot(n, moving, rng):
    """Six encoder joints (1 mrad counts, encoder noise) and a noisy 3-axis gyro, 50 Hz."""
    t = np.arange(n)[:, None] * 0.02
    phase = np.arange(6)[None, :]
    q = 0.4 * np.sin(2 * np.pi * 0.5 * t + phase) if moving else np.full((n, 6), 0.1) * phase
    q = np.round((q + rng.normal(0, 3e-4, q.shape)) / 1e-3) * 1e-3
    gyro = (0.5 * np.cos(2 * np.pi * 0.5 * t + np.arange(3)) if moving else 0.0) + rng.normal(
        0, 0.005, (n, 3)
    )
    return np.hstack([q, gyro]).astype(np.float32)


@pytest.fixture(scope="module")
def rest_guard():
    rng = np.random.default_rng(0)
    nominal = Episodes(obs=[_robot(500, True, rng) for _ in range(8)],
                       dim_names=[f"q{i}" for i in range(6)] + ["gx", "gy", "gz"])  # fmt: skip
    return StalenessGuard().fit(nominal)


def _first_flag(guard, obs):
    guard.reset()
    return next((t for t in range(obs.shape[0]) if guard.step(obs[t]) is not None), None)


def test_a_robot_lying_still_with_sensor_noise_is_not_frozen(rest_guard):
    """At rest the encoders hold their counts far longer than in the (moving) calibration, while
    the gyro keeps its noise: nothing is flagged."""
    still = _robot(1500, False, np.random.default_rng(1))
    runs = np.array([max(len(list(g)) for _, g in itertools.groupby(still[:, j]))
                     for j in range(6)])  # fmt: skip
    assert (runs > rest_guard.limit_[:6]).all()  # each joint alone looks frozen
    assert rest_guard.noisy_.tolist() == [False] * 6 + [True] * 3
    assert _first_flag(rest_guard, still) is None


def test_a_frozen_stream_and_a_stuck_joint_are_still_flagged(rest_guard):
    """Bit-identical repeats of the whole input are flagged within the gyro's limit; one joint
    stuck while the others move is flagged too; the same run moving normally is not."""
    moving = _robot(600, True, np.random.default_rng(2))
    assert _first_flag(rest_guard, moving) is None
    frozen = moving.copy()
    frozen[200:] = frozen[200]
    t = _first_flag(rest_guard, frozen)
    assert t is not None and 200 < t <= 201 + rest_guard.limit_[6:].max()
    assert rest_guard.frozen[6:].all()
    stuck = moving.copy()
    stuck[200:, 2] = stuck[200, 2]
    t = _first_flag(rest_guard, stuck)
    assert t is not None and t <= 201 + rest_guard.limit_[2] and rest_guard.frozen.tolist() == [
        False, False, True, False, False, False, False, False, False]  # fmt: skip
    still = _robot(600, False, np.random.default_rng(3))
    still[100:] = still[100]  # at rest and then the whole stream freezes: the gyro noise stops
    assert _first_flag(rest_guard, still) is not None
