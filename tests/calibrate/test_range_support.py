"""Honest observed-range bounds: a range gate on channels without a declared envelope, calibrated
on minutes of a process, must not alarm above its share of the budget on fresh data ten times as
long; where the calibration cannot support that, the gate is off on those channels and the report
says so. Declared envelopes are always watched."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from rapt.calibrate import GateConfig, fit_calibration  # noqa: E402
from rapt.calibrate.alarms import count_events  # noqa: E402

DT, T, D = 0.02, 1000, 4  # 20-s episodes of 4 channels
NAMES = [f"c{i}" for i in range(D)]


def _episodes(kind: str, rng, n: int):
    """Stationary processes: ``ar`` (AR(1), 0.4-s memory, Gaussian), ``sine`` (a bounded
    oscillation with noise), ``slow`` (AR(1), 20-s memory: minutes show a few independent values),
    ``heavy`` (AR(1) with Student-t(3) innovations)."""
    out = []
    for _ in range(n):
        if kind == "sine":
            t = np.arange(T)[:, None] * DT
            x = np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 2 * np.pi, D)) + 0.05 * rng.normal(size=(T, D))
        else:
            phi = {"ar": 0.95, "slow": 0.999, "heavy": 0.9}[kind]
            e = rng.standard_t(3, (T, D)) if kind == "heavy" else rng.normal(size=(T, D))
            e *= np.sqrt(1 - phi**2)
            x = np.zeros((T, D))
            x[0] = rng.normal(size=D)
            for k in range(1, T):
                x[k] = phi * x[k - 1] + e[k]
        scores = rng.normal(size=(T, D)) ** 2 / 2
        out.append((scores, x, np.ones(T, bool)))
    return out


def _range_events(cal, traces) -> int:
    gap = int(cal.config.event_gap_s / DT)
    return sum(count_events(r["range"] > 1.0, gap) for r in cal.stream(traces))


def _calibrate(kind, minutes, target, mode="auto", seed=0):
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 / (T * DT))
    cal = fit_calibration(_episodes(kind, rng, n), NAMES,
                          GateConfig(target_per_hour=target, use_cusum=False, range_undeclared=mode),
                          dt=DT)  # fmt: skip
    fresh = _episodes(kind, rng, 10 * n)  # ten times as long as the calibration
    return cal, _range_events(cal, fresh), 10 * n * T * DT / 3600


@pytest.mark.parametrize("kind, target", [("ar", 0.1), ("sine", 10.0)])
def test_a_supported_observed_range_holds_its_share_over_ten_times_the_calibration(kind, target):
    """10 minutes of a well-mixing process: the gate stays on (on most channels: the check is
    strict, a channel whose cross-fitted bounds cross even once is left out) and, over 100 fresh
    minutes, raises no more range alarms than its share of the budget allows (none, at 0.1/h)."""
    cal, events, hours = _calibrate(kind, 10, target)
    rep = cal.report
    assert len(rep["range_observed"]) >= D - 1
    assert sorted(rep["range_observed"] + rep["range_observed_off"]) == NAMES
    allowed = target * cal.config.range_share * hours
    assert events <= allowed and rep["range_observed_per_hour"] == pytest.approx(
        target * cal.config.range_share)
    assert any("rely on the observed range" in n for n in rep["notes"])


@pytest.mark.parametrize("kind, minutes", [("slow", 10), ("heavy", 10), ("ar", 3)])
def test_an_unsupported_observed_range_is_off_and_the_report_says_so(kind, minutes):
    """A slow or heavy-tailed process, or 3 minutes of data: bounds fitted on a part of the
    calibration crossed on the rest, so the gate is off on those channels, with a note; the
    budget goes back to the model gates."""
    cal, events, _ = _calibrate(kind, minutes, 10.0)
    rep = cal.report
    assert rep["range_observed_off"] and events == 0
    assert rep["range_observed_per_hour"] == (0.0 if not rep["range_observed"] else 2.0)
    note = next(n for n in rep["notes"] if n.startswith("range gate off"))
    assert "declare their limits" in note and "10x as long" in note


def test_forcing_the_observed_range_on_a_slow_process_breaks_the_promise():
    """What 'auto' protects against: the same slow process with the gate forced on alarms far
    above its share (2/h) on ten times the calibration."""
    cal, events, hours = _calibrate("slow", 10, 10.0, mode="on")
    assert cal.report["range_observed"] == NAMES
    assert events > 2 * cal.config.range_share * 10.0 * hours


def test_declared_channels_are_watched_whatever_the_observed_range_decides():
    rng = np.random.default_rng(3)
    eps = _episodes("slow", rng, 30)
    lo, hi = np.full(D, np.nan), np.full(D, np.nan)
    lo[0], hi[0] = -3.0, 3.0
    for mode in ("auto", "off"):
        cal = fit_calibration(eps, NAMES, GateConfig(use_cusum=False, range_undeclared=mode),
                              envelope=(lo, hi), dt=DT)  # fmt: skip
        assert cal.report["range_declared"] == 1 and "c0" not in cal.report["range_observed_off"]
        assert cal.range_hi[0] == pytest.approx(3.6)  # the declared limit and its 10 % margin
        assert set(cal.report["range_observed_off"]) == set(NAMES[1:])
        assert cal.report["range_observed_per_hour"] == 0.0


def _passing_envelope():
    """Well-mixing channels of unit scale; c0 declared at +-1, which the nominal data passes
    (the way a simulated dance passes the G1's rated knee speed), c1 declared at +-10."""
    lo, hi = np.full(D, np.nan), np.full(D, np.nan)
    lo[:2], hi[:2] = (-1.0, -10.0), (1.0, 10.0)
    return lo, hi


def test_a_declared_envelope_the_nominal_data_passes_becomes_an_observed_range_and_is_reported():
    rng = np.random.default_rng(4)
    eps, fresh = _episodes("ar", rng, 30), _episodes("ar", rng, 30)
    for mode in ("per_hour", "envelope"):
        cal = fit_calibration(eps, NAMES, GateConfig(mode=mode, use_cusum=False),
                              envelope=_passing_envelope(), dt=DT)  # fmt: skip
        rep = cal.report
        assert [c["channel"] for c in rep["range_conflicts"]] == ["c0"]
        seen = rep["range_conflicts"][0]["seen"]
        assert seen[1] > 1.2 and rep["range_conflicts"][0]["declared"] == [-1.0, 1.0]
        assert rep["range_declared"] == 1  # only c1 is still a declared limit
        assert cal.range_hi[0] >= seen[1] and cal.range_lo[0] <= seen[0]  # covers the data
        assert cal.range_hi[1] == pytest.approx(12.0)  # the other envelope untouched
        assert any("passes the declared envelope on 1 channel" in n for n in rep.notes)
        if mode == "per_hour":
            assert "c0" in rep["range_observed"] + rep["range_observed_off"]
            assert rep["range_declared_mask"] == [0, 1, 0, 0]
        assert _range_events(cal, fresh) <= 1


def test_keeping_a_passed_declared_envelope_alarms_on_nominal_data_and_says_so():
    rng = np.random.default_rng(4)
    eps = _episodes("ar", rng, 30)
    cal = fit_calibration(eps, NAMES, GateConfig(use_cusum=False, declared_conflict="keep"),
                          envelope=_passing_envelope(), dt=DT)  # fmt: skip
    assert cal.range_hi[0] == pytest.approx(1.2) and cal.report["range_declared"] == 2
    assert [c["channel"] for c in cal.report["range_conflicts"]] == ["c0"]
    assert any("declared bounds stay" in n for n in cal.report.notes)
    assert _range_events(cal, eps) > 10


def test_declared_conflict_names_its_choices():
    from rapt.errors import ConfigError

    with pytest.raises(ConfigError, match="observe or keep"):
        GateConfig(declared_conflict="widen")


def test_a_declared_envelope_passed_on_one_side_is_taken_as_passed_on_the_other():
    """c0 and c1 are one joint on the left and right (declared at +-1 each). The calibration
    happens to see only the left one pass its limit; on deployment the right one does the same.
    With the schema's mirror pairs the right joint is an observed range too, and stays quiet."""
    rng = np.random.default_rng(5)
    lo, hi = np.full(D, np.nan), np.full(D, np.nan)
    lo[:2], hi[:2] = -1.0, 1.0

    def sided(n, right_scale):
        return [(s, x * np.array([1.0, right_scale, 1.0, 1.0]), m) for s, x, m in _episodes("ar", rng, n)]

    eps, fresh = sided(30, 0.2), sided(60, 1.0)
    mirror = np.array([1, 0, -1, -1])
    cfg = GateConfig(use_cusum=False)
    plain = fit_calibration(eps, NAMES, cfg, envelope=(lo, hi), dt=DT)
    paired = fit_calibration(eps, NAMES, cfg, envelope=(lo, hi), dt=DT, mirror=mirror)
    assert [c["channel"] for c in plain.report["range_conflicts"]] == ["c0"]
    right = paired.report["range_conflicts"][1]
    assert right["channel"] == "c1" and right["mirror_of"] == "c0"
    assert paired.report["range_declared"] == 0
    assert any("mirror channel(s) on the other side (e.g. c1, mirror of c0)" in n
               for n in paired.report.notes)  # fmt: skip

    def right_events(cal):
        gap = int(cal.config.event_gap_s / DT)
        return sum(count_events((r[1][:, 1] > cal.range_hi[1]) | (r[1][:, 1] < cal.range_lo[1]), gap)
                   for r in fresh)  # fmt: skip

    assert right_events(plain) > 20  # the declared +-1.2 is crossed all the time
    assert right_events(paired) <= 1
    assert paired.range_hi[1] >= right["covered"][1] > 1.0 and paired.range_lo[1] <= right["covered"][0] < -1.0
