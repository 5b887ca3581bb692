"""Offline evaluation measures the monitor as it streams by default: gates and staleness guard."""

from __future__ import annotations

import numpy as np

from rapt.evaluate.report import episode_streams


def _frozen_from(test_set, start: int):
    """A copy of the first nominal test episode with channel 0 stuck from ``start`` (the
    session's ``test_set`` is shared by other tests: never written to)."""
    ep = test_set.select([0])
    ep.obs[0] = ep.obs[0].copy()
    ep.obs[0][start:, 0] = ep.obs[0][start, 0]
    return ep


def test_a_frozen_channel_alarms_offline_as_it_does_in_the_streaming_monitor(dynamics_dir, dynamics_ckpt,
                                                                             test_set):  # fmt: skip
    from rapt.monitor.monitor import Monitor

    ep = _frozen_from(test_set, 50)
    (s,) = episode_streams(dynamics_ckpt, ep)
    flagged = np.flatnonzero(s["staleness"] > 0)
    assert flagged.size and flagged[0] > 50 and (s["risk"][flagged] > 1.0).all()
    mon = Monitor.from_checkpoint(dynamics_dir)
    online = [mon.step(ep.obs[0][t], ep.actions[0][t]).data_quality for t in range(ep.obs[0].shape[0])]
    assert [t for t, q in enumerate(online) if q and "frozen" in q] == flagged.tolist()


def test_staleness_false_gives_the_gates_alone(dynamics_ckpt, test_set):
    ep = _frozen_from(test_set, 50)
    (gates,) = episode_streams(dynamics_ckpt, ep, staleness=False)
    (both,) = episode_streams(dynamics_ckpt, ep)
    assert "staleness" not in gates
    np.testing.assert_array_equal(both["gate_risk"], gates["risk"])
