"""rapt serve over loopback DDS: verdicts, watchdog, bad input and the safety action."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="rapt serve needs the dds extra: pip install 'rapt-monitor[dds]'")

from rapt.serve.dds import Bus  # noqa: E402
from rapt.serve.replay import Replay, VerdictListener  # noqa: E402

PERIOD_NS = 20_000_000  # the G1 monitor runs at 50 Hz
# Where a test compares served verdicts with offline scoring, the publisher (a thread of this
# process) may stall on a loaded machine; a stall longer than the watchdog's limit is a gap (a
# reset) and one longer than the command wait scores with the previous command, both by design.
# These tests give both limits room (1 s); the watchdog test keeps the real ones.
PATIENT = {"stale_after": 50.0, "command_wait": 25.0}


@contextmanager
def served(ckpt, domain, **kw):
    """rapt serve in a thread of this process; the test publishes as the robot."""
    from rapt.serve.server import ServeConfig, Server

    srv = Server(ckpt, ServeConfig(domain=domain, **kw), log=lambda m: None)
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    try:
        yield srv
    finally:
        srv.stop()
        th.join(timeout=10)
        assert not th.is_alive(), "rapt serve did not stop"


@contextmanager
def robot(domain, **listen):
    bus = Bus(domain)
    rep, lis = Replay(bus), VerdictListener(bus, **listen)
    try:
        rep.wait_for_readers(1)
        yield rep, lis
    finally:
        time.sleep(0.15)  # the last verdicts
        lis.close()


def _biased(eps, onset: int, bias: float = 0.3) -> np.ndarray:
    obs = eps.obs[0].copy()
    legs = [i for i, n in enumerate(eps.dim_names) if n.startswith("q_") and "knee" in n]
    obs[onset:, legs] += bias
    return obs


def _offline(ckpt, obs, act):
    from rapt.monitor import Monitor

    mon = Monitor.from_checkpoint(ckpt)
    mon.reset()
    return [mon.step(o, a) for o, a in zip(obs, act)]


@pytest.mark.parametrize("state_hz,steps", [(50, 200), (500, 60)])
def test_verdicts_over_dds_equal_offline_scoring(g1_nominal, g1_ckpt_dir, domain, state_hz, steps):
    """Every state tick gets a verdict, identical to scoring the same stream offline."""
    obs, act = _biased(g1_nominal, onset=steps // 2)[:steps], g1_nominal.actions[0][:steps]
    with served(g1_ckpt_dir, domain, state_hz=state_hz, **PATIENT):  # 500 Hz: every 10th
        with robot(domain) as (rep, lis):
            pub = rep.run(obs, act, g1_nominal.dim_names, state_hz=state_hz)
    got = {v.state_tick: v for v in lis.scored()}
    step_of = dict(zip(pub.ticks, pub.steps))
    assert sorted({step_of[t] for t in got}) == list(range(steps)), "a tick was lost or doubled"
    assert len(got) == steps
    want = _offline(g1_ckpt_dir, obs, act)
    served_v = sorted(got.values(), key=lambda v: v.state_tick)
    assert [v.is_anomaly for v in served_v] == [w.is_anomaly for w in want]
    assert any(w.is_anomaly for w in want) and not all(w.is_anomaly for w in want)
    np.testing.assert_allclose([v.risk for v in served_v], [w.risk for w in want], rtol=1e-4)
    assert [v.t for v in served_v] == [w.t for w in want]
    for v, w in zip(served_v, want):
        assert dict(zip(v.gate_names, v.gate_risks)).keys() == w.gates.keys()


def test_watchdog_flags_stale_after_its_limit_and_resets(g1_nominal, g1_ckpt_dir, domain):
    """When the robot stops publishing, stale verdicts follow (never before the 1.5-period limit,
    at most one a period), then a reset. How soon after the limit depends on the machine's load:
    benchmarks/bench_serve.py measures it; this test asserts only what load cannot change."""
    eps = g1_nominal
    with served(g1_ckpt_dir, domain, state_hz=50):
        with robot(domain) as (rep, lis):
            first = rep.run(eps.obs[1][:30], eps.actions[1][:30], eps.dim_names)
            time.sleep(0.3)
            second = rep.run(eps.obs[1][30:60], eps.actions[1][30:60], eps.dim_names)
    last_pub, resumed = first.times_ns[-1], second.times_ns[0]
    stale = [h for h in lis.heard if h.verdict.data_quality.startswith("stale: no rt/lowstate for")
             and last_pub < h.sent_ns < resumed]
    assert stale, "no stale verdict after the publisher stopped"
    delay = stale[0].sent_ns - last_pub
    assert delay > 1.5 * PERIOD_NS, f"stale after {delay / 1e6:.1f} ms, before the limit"
    assert all(h.verdict.is_anomaly and h.verdict.risk == np.inf for h in stale)
    gaps = np.diff([h.sent_ns for h in stale])
    assert (gaps >= 0.9 * PERIOD_NS).all(), "more than one stale verdict in a period"
    after = [h.verdict for h in lis.heard if h.sent_ns > stale[-1].sent_ns
             and not h.verdict.data_quality]
    assert after[0].t == 0, "the monitor did not reset after the gap"


def test_bad_crc_and_nan_are_flagged_never_nominal(g1_nominal, g1_ckpt_dir, domain):
    """A LowState_ with a wrong CRC, or a NaN joint angle, gives an anomalous verdict saying why
    (also on rt/diagnostics)."""
    eps = g1_nominal

    def corrupt(t, rec):
        if t == 10:
            rec["crc"] ^= 0x1
        if t == 20:
            rec["motor_state"]["q"][3] = np.nan

    with served(g1_ckpt_dir, domain, state_hz=50, diagnostics=True):
        with robot(domain, diagnostics=True) as (rep, lis):
            pub = rep.run(eps.obs[2][:30], eps.actions[2][:30], eps.dim_names, edit=corrupt)
    by_tick = {}
    for h in lis.heard:
        by_tick.setdefault(h.verdict.state_tick, []).append(h.verdict)
    crc = by_tick[pub.ticks[10]]
    assert len(crc) == 1 and crc[0].data_quality.startswith("crc: LowState_ tick")
    assert crc[0].is_anomaly and crc[0].bad_messages == 1
    nan = by_tick[pub.ticks[20]][0]
    assert nan.is_anomaly and nan.data_quality and nan.risk == np.inf
    nominal = [by_tick[pub.ticks[t]][0] for t in (5, 15, 25)]
    assert all(not v.data_quality for v in nominal)
    # the same verdicts as ROS 2 diagnostics: ERROR (2) for the corrupt message
    status = [d.status[0] for d in lis.diagnostics]
    assert len(status) == len(lis.heard)
    assert any(s.level == 2 and s.message.startswith("crc:") for s in status)
    assert {s.name for s in status} == {"rapt/monitor"}


@pytest.mark.parametrize("safety", ["off", "damp"])
def test_damping_command_only_when_enabled(g1_nominal, g1_ckpt_dir, domain, safety):
    """On an alarm, a damping LowCmd_ (kp 0, kd set, valid CRC) and rt/rapt/alarm appear only
    with safety 'damp'; with 'off' rapt serve never writes to rt/lowcmd."""
    from rapt.serve import codec
    from rapt.serve.g1 import is_damping

    obs, act = _biased(g1_nominal, onset=40)[:80], g1_nominal.actions[0][:80]
    with served(g1_ckpt_dir, domain, state_hz=50, safety=safety, damping_kd=3.0, **PATIENT):
        with robot(domain, lowcmd=True, alarm=True) as (rep, lis):
            pub = rep.run(obs, act, g1_nominal.dim_names)
    alarms = [v for v in lis.scored() if v.is_anomaly]
    assert alarms, "the biased stream did not raise an alarm"
    if safety == "off":
        assert lis.lowcmds == [] and lis.alarms == []
        return
    first_alarm_tick = min(v.state_tick for v in alarms)
    assert pub.steps[pub.ticks.index(first_alarm_tick)] >= 40
    assert len(lis.lowcmds) >= 80 - 40 - 10  # one per state message after the alarm
    for cmd in lis.lowcmds:
        assert is_damping(cmd) and codec.crc_ok(cmd)
        np.testing.assert_array_equal(cmd["motor_cmd"]["kd"][:29], 3.0)
        np.testing.assert_array_equal(cmd["motor_cmd"]["kp"], 0.0)
    assert len(lis.alarms) == 1 and lis.alarms[0].raised
    assert all(v.alarm_latched for v in lis.scored() if v.state_tick > first_alarm_tick)
