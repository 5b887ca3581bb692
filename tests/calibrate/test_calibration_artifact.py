"""The calibration artifact: checkpoints written before the typed report still load, read back
the same figures and write the same file; one definition of alarm events and their bound."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rapt.calibrate.alarms import AlarmRate, count_alarms, count_events, event_starts, poisson_upper
from rapt.calibrate.gates import Calibration
from rapt.calibrate.report import CalibrationReport, DeploymentReport
from rapt.calibrate.summary import summary_lines
from rapt.checkpoint import Checkpoint

FIXTURES = Path(__file__).parents[1] / "fixtures"
PER_HOUR = FIXTURES / "checkpoint_calibrated_pre_typed"
TARGET_FAR = FIXTURES / "checkpoint_target_far_pre_typed"


def _stored(path: Path) -> dict:
    return json.loads((path / "calibration.json").read_text())


def _close(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return a == pytest.approx(b, rel=1e-9, nan_ok=True)
    return a == b


def test_per_hour_checkpoint_from_before_the_typed_report_loads_with_its_figures():
    """The held-out rate, bound, events by gate, tail check and deployment report read back."""
    stored = _stored(PER_HOUR)["report"]
    cal = Checkpoint.load(PER_HOUR).require_calibration()
    rep = cal.report
    assert isinstance(cal, Calibration) and isinstance(rep, CalibrationReport)
    assert (rep.mode, rep.n_episodes, rep.n_steps) == ("per_hour", stored["n_episodes"],
                                                       stored["n_steps"])  # fmt: skip
    assert rep.held_out.events == stored["holdout_alarm_events"]
    assert rep.held_out.per_hour == pytest.approx(stored["achieved_per_hour"])
    assert rep.held_out.upper_bound == pytest.approx(stored["per_hour_upper_bound"], rel=1e-9)
    assert rep.held_out.events_by_gate == stored["holdout_events_by_gate"]
    checks = stored.get("tail_validation")  # absent: the tail fit fell back on so little data
    assert rep.tail_check is None if checks is None else [c.observed for c in rep.tail_check] == [
        r["observed"] for r in checks]  # fmt: skip
    dep = rep.deployment
    assert isinstance(dep, DeploymentReport) and dep.chunk_s == 2.0
    assert dep.rate.events == stored["deployment"]["cv_false_alarms"]
    assert dep.rate.upper_bound == pytest.approx(stored["deployment"]["false_alarms_per_hour_upper"])
    assert "cannot show" in dep.warning
    assert cal.config.persistence_k == 2 and cal.config.persistence_n == 3


def test_pre_typed_reports_write_back_the_same_keys_and_values(tmp_path):
    """Loading and saving an old checkpoint keeps its calibration.json figures (new keys only
    add), so tools reading the file see what they saw before."""
    for src in (PER_HOUR, TARGET_FAR):
        old = _stored(src)
        saved = Checkpoint.load(src).save(tmp_path / src.name)
        new = _stored(saved)
        cfg_new, cfg_old = new.pop("config"), old.pop("config")
        assert {k: cfg_new[k] for k in cfg_old} == cfg_old  # settings added later only add
        assert {k: v for k, v in new.items() if k != "report"} == {
            k: v for k, v in old.items() if k != "report"}  # fmt: skip
        dep_new = new["report"].pop("deployment", None)
        dep_old = old["report"].pop("deployment", None)
        assert _close(new["report"], old["report"]), src.name
        if dep_old is not None:
            assert _close({k: dep_new[k] for k in dep_old}, dep_old)
        again = Checkpoint.load(saved).calibration
        assert again.report == Checkpoint.load(src).calibration.report


def test_target_far_checkpoint_reads_its_episode_false_alarm_rate():
    """A target_far calibration keeps its episode rate, bound and where it was chosen."""
    stored = _stored(TARGET_FAR)["report"]
    rep = Checkpoint.load(TARGET_FAR).calibration.report
    assert rep.far.achieved == pytest.approx(stored["achieved_far"])
    assert rep.far.upper_bound == pytest.approx(stored["far_upper_bound"])
    assert rep.far.chosen_on == stored["far_chosen_on"] and rep.warning == stored["warning"]
    assert rep.fit["tau_max"] == stored["tau_max"]


def test_the_report_still_reads_as_the_flat_dict_of_the_file():
    """Code written against the dict report keeps working: keys, get, in, and from_dict."""
    ck = Checkpoint.load(PER_HOUR)
    stored = _stored(PER_HOUR)["report"]
    rep = ck.calibration.report
    assert rep["holdout_alarm_events"] == stored["holdout_alarm_events"]
    assert rep.get("score_q50") == stored["score_q50"] and "range_observed" in rep
    assert Calibration.from_dict(ck.calibration) is ck.calibration
    assert Calibration.from_dict(ck.calibration.to_dict()).report == rep


def test_the_summary_names_the_configured_confidence():
    """The summary says the calibration's own confidence, not a fixed 95 %."""
    from dataclasses import replace

    cal = Checkpoint.load(PER_HOUR).calibration
    lines = summary_lines(replace(cal, config=replace(cal.config, confidence=0.9)))
    assert any("at 90% confidence" in line for line in lines)
    assert any(line.startswith("deployment false alarms") for line in lines)
    assert any(line.startswith("warning: ") and "cannot show" in line for line in lines)


BASE_RISKS = [-math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 6.012, 6.012, 5.499, 5.499, 6.112, 6.112, 5.238,
              5.238, 10.579, 10.579, 7.143, 4.423, 7.143, 5.666]  # fmt: skip
"""The risks the code that wrote the fixture gave on the probe below (persistence 2/3: the first
step has no window yet)."""


def test_an_old_checkpoint_still_drives_the_monitor_as_before():
    """The fixture's calibration gives the monitor the same risks as the code that wrote it."""
    from rapt.monitor import Monitor

    ck = Checkpoint.load(PER_HOUR)
    mon = Monitor.from_checkpoint(PER_HOUR, backend="numpy")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(20, len(ck.dim_names))).astype(np.float32)
    act = rng.normal(size=(20, ck.model.action_dim)).astype(np.float32)
    risks = [mon.step(o, a).risk for o, a in zip(obs, act)]
    assert risks == pytest.approx(BASE_RISKS, abs=1e-3)


def test_alarm_events_merge_within_the_gap_and_count_by_gate():
    """Runs closer than the gap are one event; each event is credited to its deciding gate."""
    alarm = np.array([0, 1, 1, 0, 1, 0, 0, 0, 1, 0], bool)
    assert event_starts(alarm, 1) == [1, 4, 8] and count_events(alarm, 2) == 2
    z = np.zeros(10)
    stream = {"risk": alarm * 2.0, "local": alarm * 2.0, "global": z, "range": z, "cusum": z}
    stream["range"] = np.where(np.arange(10) == 8, 5.0, 0.0)
    rate = count_alarms([stream], dt=0.5, event_gap_s=1.0)
    assert (rate.events, rate.episodes_alarmed) == (2, 1)
    assert rate.events_by_gate == {"local": 1, "range": 1}
    assert rate.hours == pytest.approx(5 / 3600)


def test_poisson_bound_is_exact_and_adds_over_folds():
    """The bound matches the chi-square form; two folds add their events and hours."""
    assert poisson_upper(0, 1.0) == pytest.approx(-math.log(0.05))
    assert poisson_upper(3, 1.0) == pytest.approx(7.7537, abs=1e-3)
    assert poisson_upper(2000, 7.0) == pytest.approx(296.449, rel=1e-5)
    a = AlarmRate(1, 0.5, 3, 1, 0.95, {"local": 1})
    b = AlarmRate(2, 1.5, 4, 2, 0.95, {"local": 1, "cusum": 1})
    s = a + b
    assert (s.events, s.hours, s.events_by_gate) == (3, 2.0, {"local": 2, "cusum": 1})
    assert s.upper_bound == pytest.approx(poisson_upper(3, 2.0))


def test_the_summary_says_what_the_staleness_guard_watches():
    from dataclasses import replace

    from rapt.data.synthetic import generate_oscillators
    from rapt.monitor.staleness import StalenessGuard

    cal = Checkpoint.load(PER_HOUR).calibration
    eps = generate_oscillators(6, 4.0, seed=3)
    eps.obs[0][:, 0] = eps.obs[1][:, 0] = 1.0  # constant on every episode: never flagged
    for o in eps.obs[2:]:
        o[:, 0] = 1.0
    guard = StalenessGuard().fit(eps).to_dict()
    d = len(guard["max_run"])
    (line,) = [ln for ln in summary_lines(replace(cal, staleness=guard)) if "staleness" in ln]
    assert f"{d - 1} of {d} channel(s) watched" in line and "1 constant in calibration" in line
    assert not any("staleness" in ln for ln in summary_lines(replace(cal, staleness=None)))
