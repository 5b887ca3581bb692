"""The physical consistency checks and the rules over them, on a constructed walking log.

The log (conftest.py) is built so that physics holds when nothing is wrong. Each test corrupts one thing the way a fault
would and checks the signature and the ranking.
"""

from __future__ import annotations

import numpy as np
import pytest

from rapt.channels import ChannelSchema
from rapt.diagnose import offline_rank
from rapt.diagnose.offline import offline_scores
from rapt.explain.physical import physical_checks

DT, T, ONSET = 0.02, 700, 400  # as the walking log of conftest.py


def _schema(names: list[str]) -> ChannelSchema:
    """The roles of the constructed log, declared the way a user's role map would."""
    roles = {"q_": "joint_pos", "dq_": "joint_vel", "act_": "last_action"}
    rmap: dict[str, dict] = {}
    for n in names:
        for prefix, role in roles.items():
            if n.startswith(prefix):
                rmap[n] = {"role": role, "joint": n[len(prefix) :]}
        if n.startswith("base_ang_vel_"):
            rmap[n] = {"role": "gyro", "axis": n[-1]}
        elif n.startswith("proj_grav_"):
            rmap[n] = {"role": "gravity", "axis": n[-1]}
        elif n.startswith("cmd_"):
            rmap[n] = {"role": "command", "axis": n[4:]}
    return ChannelSchema.from_role_map(names, rmap, source="test role map")


def _evidence(obs, names, actions, action_names, detection: int = ONSET + 5):
    """A minimal evidence package around ``detection`` with the physical checks."""
    return {
        "detection": {
            "step": detection,
            "time_from_start_s": detection * DT,
            "persistence": 1.0,
            "gates": {"local": [], "range": [], "global": True},
        },
        "saliency": {"group_shares": {"legs": 0.4, "imu": 0.2, "actions": 0.3, "arms": 0.1}},
        "signatures": [],
        "concentration": 0.1,
        "context": {},
        "episode": {"dt": DT},
        "checks": physical_checks(
            obs, _schema(names), actions, action_names, DT, detection, detection - 2
        ),
    }


def _keys(ev) -> list[str]:
    return [r["key"] for r in offline_rank(ev)]


@pytest.fixture
def walk(walklog):
    return walklog.walk()


def test_consistent_log_fires_no_physical_rule(walk):
    """Nothing broken: the checks report nominal values and no check-based rule scores."""
    ev = _evidence(*walk)
    ck = ev["checks"]
    assert ck["frozen"] == [] and ck["replayed"]["steps"] == 0
    assert 0.7 < ck["position_velocity"]["noise_ratio"] < 1.4
    assert 0.8 < ck["imu"]["gyro_gain"] < 1.25 and ck["imu"]["gyro_offset"] < 0.05
    assert ck["tracking"]["lag_change"] == 0
    ev_plain = {**ev, "checks": {}}
    assert offline_scores(ev) == offline_scores(ev_plain)


def test_frozen_joint_ranks_frozen_sensor_first(walk):
    """A joint encoder stuck at its last value: zero variance -> frozen_sensor first."""
    obs, names, actions, anames = walk
    for n in ("q_left_knee", "dq_left_knee"):
        j = names.index(n)
        obs[ONSET:, j] = obs[ONSET - 1, j]
    ev = _evidence(obs, names, actions, anames)
    assert {f["name"] for f in ev["checks"]["frozen"]} == {"q_left_knee", "dq_left_knee"}
    assert _keys(ev)[0] == "frozen_sensor"


def test_swapped_pair_ranks_swapped_channels(walk):
    """Left and right knee readings exchanged: equal and opposite jumps -> swapped_channels."""
    obs, names, actions, anames = walk
    for kind in ("q_", "dq_"):
        a, b = names.index(kind + "left_knee"), names.index(kind + "right_knee")
        obs[ONSET:, [a, b]] = obs[ONSET:, [b, a]]
    ev = _evidence(obs, names, actions, anames)
    assert set(ev["checks"]["position_velocity"]["swap"]["pair"]) == {"left_knee", "right_knee"}
    assert "swapped_channels" in _keys(ev)


def test_replayed_readings_rank_observation_latency_first(walk):
    """A stale buffer: from the onset every sensor reading arrives 4 steps late."""
    obs, names, actions, anames = walk
    sensors = [j for j, n in enumerate(names) if not n.startswith(("cmd_", "act_"))]
    obs[ONSET:, sensors] = obs[ONSET - 4 : -4, sensors].copy()
    ev = _evidence(obs, names, actions, anames)
    assert ev["checks"]["replayed"] == {"steps": 4, "lag": 4}
    assert _keys(ev)[0] == "observation_latency"


def test_scaled_gyro_ranks_sensor_scaling_first(walk):
    """The gyro reports twice the true rate: it no longer matches the turning gravity."""
    obs, names, actions, anames = walk
    for c in "xyz":
        obs[ONSET:, names.index("base_ang_vel_" + c)] *= 2.0
    ev = _evidence(obs, names, actions, anames)
    assert 1.7 < ev["checks"]["imu"]["gyro_gain"] < 2.3
    assert _keys(ev)[0] == "sensor_scaling"


def test_noisy_sensors_rank_sensor_noise_first(walk):
    """Extra white noise on every joint reading."""
    obs, names, actions, anames = walk
    rng = np.random.default_rng(1)
    for j, n in enumerate(names):
        if n.startswith(("q_", "dq_")):
            obs[ONSET:, j] += rng.normal(0, 0.05 if n.startswith("q_") else 1.0, T - ONSET)
    ev = _evidence(obs, names, actions, anames)
    assert ev["checks"]["position_velocity"]["noise_ratio"] > 3
    assert _keys(ev)[0] == "sensor_noise"


def test_slower_loop_points_at_latency(walk):
    """From the onset the joints respond 4 steps later to their targets (the readings are
    consistent among themselves): a latency cause leads."""
    obs, names, actions, anames = walk
    joints = [j for j, n in enumerate(names) if n.startswith(("q_", "dq_"))]
    obs[ONSET:, joints] = obs[ONSET - 4 : -4, joints].copy()
    ev = _evidence(obs, names, actions, anames)
    assert ev["checks"]["tracking"]["lag_change"] == 4
    assert _keys(ev)[0] in ("action_latency", "observation_latency")
