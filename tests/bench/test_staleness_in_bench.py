"""The false-alarm benchmark measures the monitor as deployed: gates and the staleness guard."""

from __future__ import annotations

import numpy as np

from rapt.bench.false_alarms import with_staleness
from rapt.calibrate.alarms import GATES, count_alarms, deciding_gate
from rapt.data.synthetic import generate_oscillators
from rapt.monitor.staleness import StalenessGuard


def _quiet(n: int) -> dict[str, np.ndarray]:
    return {"risk": np.zeros(n), **{g: np.zeros(n) for g in GATES}}


def test_a_frozen_sensor_alarms_through_the_guard_and_nominal_runs_stay_quiet():
    guard = StalenessGuard().fit(generate_oscillators(20, 4.0, seed=21)).to_dict()
    frozen = generate_oscillators(4, 4.0, "freeze", seed=23)
    nominal = generate_oscillators(4, 4.0, seed=22)
    fs = with_staleness([_quiet(e.length) for e in frozen], frozen, guard)
    for s, ep in zip(fs, frozen):
        hit = np.flatnonzero(s["risk"] > 1.0)
        assert hit.size and hit[0] >= ep.onset
        assert deciding_gate(s, int(hit[0])) == "staleness"
    ns = with_staleness([_quiet(e.length) for e in nominal], nominal, guard)
    assert count_alarms(ns, nominal.dt, 1.0).events == 0


def test_without_guard_statistics_the_streams_are_left_as_they_are():
    eps = generate_oscillators(2, 4.0, "freeze", seed=23)
    streams = with_staleness([_quiet(e.length) for e in eps], eps, None)
    assert all("staleness" not in s and not s["risk"].any() for s in streams)


def test_the_row_keeps_the_gates_only_figures_beside_the_guarded_ones():
    from rapt.bench.false_alarms import _gates_only
    from rapt.calibrate.gates import GateConfig

    class _Cal:
        config = GateConfig()

    guard = StalenessGuard().fit(generate_oscillators(20, 4.0, seed=21)).to_dict()
    frozen = generate_oscillators(4, 4.0, "freeze", seed=23)
    streams = with_staleness([_quiet(e.length) for e in frozen], frozen, guard)
    assert _gates_only(streams, frozen, _Cal())["caught_after_onset"] == 0.0
    assert all((s["risk"] > 1.0).any() for s in streams)
