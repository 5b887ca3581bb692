"""What a new user hits on a real CSV log: time columns, CSV mappings, readable output."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from rapt._text import duration
from rapt.checkpoint import Checkpoint
from rapt.data.synthetic import generate_oscillators
from rapt.errors import ConfigError, DataError
from rapt.robot_io.csv_log import write_csv_log
from rapt.robot_io.mapping import mapping_from_dict
from rapt.robot_io.score import read_log


@pytest.mark.parametrize(
    "seconds, text",
    [(0.02, "0.02 s"), (2.0, "2 s"), (2.5, "2.5 s"), (45.2, "45 s"), (1.8 * 60, "1.8 min"),
     (0.03 * 60, "1.8 s"), (4 * 3600, "4.0 h")],
)  # fmt: skip
def test_short_durations_read_in_seconds_not_zero_minutes(seconds, text):
    assert duration(seconds) == text


# ----------------------------------------------------------------------------- helpers
def cli(*args):
    """Run a rapt command in this process; output with stderr mixed in."""
    from typer.testing import CliRunner

    from rapt.cli.main import app

    r = CliRunner().invoke(app, [str(a) for a in args])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    return SimpleNamespace(returncode=r.exit_code, out=" ".join(r.output.split()))


def _write(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def _report(res) -> str:
    from rich.console import Console

    from rapt.cli.robot import print_log_report

    con = Console(record=True, width=2000)
    print_log_report(res, console=con)
    return con.export_text()


# ----------------------------------------------------------------------------- time columns
@pytest.mark.parametrize(
    "name, scale, offset, unit",
    [("Time(s)", 1.0, 0.0, "seconds"), ("timestamp", 1.0, 3.0, "seconds"),
     ("t", 1.0, 0.0, "seconds"), ("time_s", 1.0, 0.0, "seconds"),
     ("time [s]", 1.0, 0.0, "seconds"), ("stamp", 1.0, 0.0, "seconds"),
     ("time_ms", 1e3, 0.0, "milliseconds"), ("Time (ms)", 1e3, 0.0, "milliseconds"),
     ("time_ns", 1e9, 0.0, "nanoseconds"), ("stamp_us", 1e6, 0.0, "microseconds"),
     # rostopic echo -p: '%time' in epoch nanoseconds, no unit in the name
     ("%time", 1e9, 1.7e9, "nanoseconds"), ("timestamp", 1e3, 1.7e9, "milliseconds")],
)  # fmt: skip
def test_common_time_column_names_and_units_are_read(tmp_path, name, scale, offset, unit):
    """Rows every 20 ms under any common time name and unit give a 50 Hz log of 100 steps."""
    rows = [
        [f"{(offset + k * 0.02) * scale:.6f}", np.sin(k / 7), np.cos(k / 5)] for k in range(100)
    ]
    p = _write(tmp_path / "log.csv", [name, "a", "b"], rows)
    res, m = read_log(p, None)
    assert m.dim_names == ["a", "b"]  # the time column is not taken for a channel
    assert res.episodes.dt == pytest.approx(0.02) and res.episodes.n_steps == 100
    assert f"column {name!r} in {unit}" in _report(res)


def test_a_second_time_column_is_not_taken_for_a_channel(tmp_path):
    """rostopic's CSV: '%time' (epoch ns) is the time; 'field.header.stamp' is no channel."""
    rows = [[int((1.7e9 + k * 0.02) * 1e9), int((1.7e9 + k * 0.02) * 1e9), k % 5, float(np.sin(k))]
            for k in range(50)]  # fmt: skip
    p = _write(tmp_path / "echo.csv", ["%time", "field.header.stamp", "mode", "field.x"], rows)
    res, m = read_log(p, None)
    assert m.dim_names == ["mode", "field.x"] and res.episodes.n_steps == 50


def test_the_mapping_names_the_time_column_and_its_unit(tmp_path):
    """'time_column:' and 'time_unit:' read a column no rule would take; a wrong name is named."""
    rows = [[k * 20, k % 3, float(np.sin(k / 9))] for k in range(50)]
    p = _write(tmp_path / "log.csv", ["clock_a", "mode", "a"], rows)
    m = {"rate_hz": 50, "time_column": "clock_a", "time_unit": "ms",
         "observation": [{"names": ["a"]}]}  # fmt: skip
    res, _ = read_log(p, m)
    assert res.episodes.n_steps == 50 and res.episodes.dim_names == ["a"]
    with pytest.raises(ConfigError, match=r"time_column 'clock' is not a column of .*log.csv.*"
                       r"'clock_a', 'mode', 'a'.*fix 'time_column:'"):  # fmt: skip
        read_log(p, {**m, "time_column": "clock"})
    with pytest.raises(ConfigError, match="time_unit='min'.*'s', 'ms', 'us', 'ns'"):
        mapping_from_dict({**m, "time_unit": "min"})


def test_a_csv_without_a_time_column_names_the_file_the_columns_and_the_fix(tmp_path):
    p = _write(tmp_path / "go1.csv", ["clock", "q1", "q2"], [[0.0, 1.0, 2.0], [0.02, 1.0, 2.0]])
    with pytest.raises(DataError) as e:
        read_log(p, None)
    msg = str(e.value)
    assert "go1.csv" in msg and "'clock', 'q1', 'q2'" in msg
    assert "'Time(s)'" in msg and "time_column: NAME" in msg


# ----------------------------------------------------------------------------- CSV mappings
def test_a_csv_mapping_needs_no_topic_but_a_bag_mapping_does(tmp_path):
    """Without 'topic:' an entry reads the CSV columns its names (or fields) give; its kind,
    group and envelope reach the schema. The same mapping on a message log is refused."""
    rows = [[k * 0.02, float(np.sin(k / 9)), float(np.cos(k / 9)), 0.1 * k] for k in range(60)]
    p = _write(tmp_path / "log.csv", ["Time(s)", "gyro_x", "gyro_y", "raw_v"], rows)
    m = mapping_from_dict({
        "rate_hz": 50,
        "observation": [
            {"names": ["gyro_x", "gyro_y"], "kind": "gyro", "group": "imu",
             "envelope": [-2.0, 2.0]},
            {"names": ["speed"], "field": "raw_v", "scale": 2.0, "group": "base"},
        ],
    }, source="csv.yaml")  # fmt: skip
    res, _ = read_log(p, m)
    assert res.episodes.dim_names == ["gyro_x", "gyro_y", "speed"]
    np.testing.assert_allclose(res.episodes.obs[0][:3, 2], [0.0, 0.2, 0.4], atol=1e-6)
    schema = m.channel_schema()
    assert [c.group for c in schema.channels] == ["imu", "imu", "base"]
    assert schema.channels[0].role == "gyro" and schema.channels[0].hi == 2.0
    from rapt.robot_io.extract import read_streams

    with pytest.raises(ConfigError, match=r"csv.yaml: observation\[0\]: missing 'topic:'"):
        read_streams(tmp_path / "run.mcap", m)


# ----------------------------------------------------------------------------- log report
def test_csv_logs_get_no_header_stamp_clock_hint(tmp_path):
    """A CSV log says which column is its time; only message logs with header stamps get the
    'try clock: ...' hint."""
    from rapt.robot_io.extract import Stream
    from rapt.robot_io.resample import resample

    eps = generate_oscillators(1, 4.0, seed=3)
    res, _ = read_log(write_csv_log(eps, tmp_path / "log.csv"), None)
    text = _report(res)
    assert "time: column 'time' in seconds" in text and "try 'clock" not in text
    m = mapping_from_dict({"observation": [{"names": ["a"], "topic": "/a", "field": "v"}]})
    t = np.arange(0, 2_000_000_000, 20_000_000)
    v = np.sin(np.arange(t.size))[:, None]
    for stamped, hint in ((False, False), (True, True)):
        r = resample([Stream(m.observation[0], t, v, "log", stamped)], m, 0.02)
        assert ("try 'clock: header'" in _report(r)) == hint


def _multi_rate(hz, jitter_ms=0.0, n_s=4.0, seed=0):
    """Three sources at ``hz`` each, as streams with a mapping."""
    from rapt.robot_io.extract import Stream

    m = mapping_from_dict({"observation": [
        {"names": [f"s{i}"], "topic": f"/t{i}", "field": "v"} for i in range(3)]})  # fmt: skip
    rng = np.random.default_rng(seed)
    out = []
    for i, src in enumerate(m.observation):
        t = np.arange(0, n_s, 1 / hz) + i * 1e-4
        t = np.sort(t + rng.uniform(0, jitter_ms / 1e3, t.size))
        out.append(Stream(src, (t * 1e9).astype(np.int64), rng.normal(size=(t.size, 1))))
    return m, out


def test_a_requested_downsample_prints_no_resampling_warning():
    """200 Hz sources on a 50 Hz monitor leave 75 % of messages unused, as asked: no line.
    Bursts beyond what the rates explain give one line for all sources, not one per source."""
    from rapt.robot_io.resample import resample

    m, streams = _multi_rate(200.0)
    res = resample(streams, m, 0.02)
    assert all(u["dropped_fraction"] > 0.7 for u in res.sources.values())
    assert "resampling" not in _report(res) and "unused" not in _report(res)
    m, streams = _multi_rate(50.0, jitter_ms=15.0, seed=1)  # a jittery recorder, no gap
    res = resample(streams, replace(m, max_gap_ms=100.0), 0.02)
    assert not res.gaps
    lines = [ln for ln in _report(res).splitlines() if "resampling" in ln or "unused" in ln]
    assert len(lines) == 1 and "resampling to 50 Hz" in lines[0]
    assert all(f"/t{i}" in lines[0] for i in range(3))


# ----------------------------------------------------------------------------- train on a short CSV
@pytest.fixture(scope="module")
def short_csv(tmp_path_factory):
    """14 s of a 'Time(s)' CSV log (oscillators): what a new user trains on."""
    eps = generate_oscillators(1, 14.0, seed=41)
    d = tmp_path_factory.mktemp("short")
    p = write_csv_log(eps, d / "raw.csv")
    lines = p.read_text().splitlines()
    lines[0] = lines[0].replace("time,", "Time(s),", 1)
    (d / "log.csv").write_text("\n".join(lines) + "\n")
    return d / "log.csv"


def test_train_on_two_second_pieces_warns_loudly_and_prints_no_raw_python_warning(
    short_csv, tmp_path
):
    """Train's own calibration on one 2-s piece: a loud warning with the numbers and the fixes;
    Python's RuntimeWarning display (file path and source line) never reaches the user."""
    r = cli(
        "train", short_csv, "--chunk-s", 2, "--preset", "tiny", "--max-updates", 5,
        "--objective", "forward_dynamics", "--window", 16, "-o", tmp_path / "ck",
    )  # fmt: skip
    assert r.returncode == 0, r.out
    assert (
        "RuntimeWarning" not in r.out
        and ".py:" not in r.out
        and "calibrate_checkpoint(" not in r.out
    )
    assert "0.0 min" not in r.out and "calibration 2 s (1;" in r.out
    assert "WARNING: the gates were calibrated on 2 s of log (1 piece(s))" in r.out
    share = int(r.out.split("they flag ")[1].split("%")[0])
    assert share > 5
    assert "rapt calibrate-logs CKPT LOG" in r.out and "--chunk-s" in r.out


def test_train_calibration_check_is_quiet_when_the_gates_hold(osc_ckpt_dir):
    """200 s of calibration and nominal validation within the gates: no warning."""
    from rapt.robot_io.train_logs import calibration_check

    split = SimpleNamespace(
        val=generate_oscillators(4, 10.0, seed=5), calib=generate_oscillators(20, 10.0, seed=2)
    )
    chk = calibration_check(Checkpoint.load(osc_ckpt_dir), split)
    assert chk["calibration_s"] == pytest.approx(200.0)
    assert chk["validation_flagged_fraction"] <= 0.05 and "warning" not in chk


def test_calibrate_from_logs_takes_the_chunk_length_its_error_suggests(osc_ckpt_dir, tmp_path):
    ck = shutil.copytree(osc_ckpt_dir, tmp_path / "ck")
    log = write_csv_log(generate_oscillators(1, 6.0, seed=7), tmp_path / "six.csv")
    r = cli("calibrate", ck, log, "--from-logs", "--mode", "envelope")
    assert r.returncode == 2 and "lower --chunk-s" in r.out
    r = cli("calibrate", ck, log, "--from-logs", "--mode", "envelope", "--chunk-s", 2)
    assert r.returncode == 0, r.out
    assert "calibrated on 6 s of nominal logs" in r.out
    assert Checkpoint.load(ck).calibration.report.deployment.chunk_s == 2.0
    r = cli("calibrate", ck, tmp_path / "eps.npz", "--chunk-s", 2)
    assert r.returncode == 2 and "--from-logs" in r.out


def test_info_shows_the_stored_deployment_false_alarm_report(osc_ckpt_dir, tmp_path):
    ck = shutil.copytree(osc_ckpt_dir, tmp_path / "ck")
    logs = [write_csv_log(generate_oscillators(2, 20.0, seed=8), tmp_path / f"r{i}.csv", episode=i)
            for i in range(2)]  # fmt: skip
    r = cli("calibrate-logs", ck, *logs, "--json", tmp_path / "rep.json")
    assert r.returncode == 0, r.out
    rep = json.loads((tmp_path / "rep.json").read_text())
    out = cli("info", ck).out
    assert "deployment false alarms (calibrated on 40 s of logs" in out
    assert f"{rep['false_alarms_per_hour']:.2f} per hour cross-validated" in out
    assert f"upper bound {rep['false_alarms_per_hour_upper']:.2f} per hour" in out
    assert "cannot show" in out  # the stored warning too


# ----------------------------------------------------------------------------- scoring output
def _v(risk, gate="local", triggered=("a",), dq=None):
    from rapt.monitor.verdict import Verdict

    gates = {"local": 0.0, "global": 0.0, "range": 0.0}
    gates[gate if gate != "data_quality" else "local"] = risk
    return Verdict(0, risk > 1.0 or dq is not None, risk, gates, tuple(triggered) if risk > 1 else (),
                   np.zeros(1), data_quality=dq)  # fmt: skip


def test_an_alarm_event_reports_its_start_duration_and_peak_risk():
    """A 3.4-s alarm whose risk climbs from 1.16 to 20 is one event of 3.4 s at peak risk 20."""
    from rapt.robot_io.score import alarm_events, gate_breakdown

    risks = [0.3] * 10 + list(np.linspace(1.16, 20.0, 100)) + list(np.linspace(20.0, 1.5, 70))
    risks += [0.4] * 20 + [3.0] * 5
    seg = [_v(r, "range" if i >= 200 else "local") for i, r in enumerate(risks)]
    t = 100.0 + 0.02 * np.arange(len(seg))
    ev = alarm_events([seg], [t], 0.02)
    assert len(ev) == 2
    assert ev[0].start_s == pytest.approx(100.2) and ev[0].duration_s == pytest.approx(3.4)
    assert ev[0].peak_risk == pytest.approx(20.0) and ev[0].peak_s == pytest.approx(102.18)
    assert ev[1].duration_s == pytest.approx(0.1) and ev[1].gate == "range"  # open at the end

    g = gate_breakdown([seg], ev)
    assert g["local"]["anomalous_steps"] == 170 and g["range"]["anomalous_steps"] == 5
    assert g["local"]["share_of_anomalous_steps"] == pytest.approx(170 / 175)
    assert g["range"]["events"] == 1 and g["global"]["anomalous_steps"] == 0


def test_an_event_over_unscorable_input_is_strict_json():
    """A NaN or stale step (risk inf) inside an event gives peak_risk null, never Infinity."""
    import json

    from rapt.cli.robot import event_line
    from rapt.robot_io.score import alarm_events

    seg = [_v(r, "local") for r in [0.3] * 5 + [2.0, np.inf, 3.0] + [0.3] * 5]
    (ev,) = alarm_events([seg], [0.02 * np.arange(len(seg))], 0.02)
    d = ev.to_dict()
    assert d["peak_risk"] is None and d["unscorable_input"]
    json.dumps(d, allow_nan=False)  # raises on Infinity
    assert "unscorable input" in event_line(d)


@pytest.fixture(scope="module")
def faulty_csv(tmp_path_factory):
    """A nominal oscillator run, then a bias on one channel from 3 s: a long alarm."""
    eps = generate_oscillators(1, 8.0, seed=51)
    eps.obs[0][150:, 1] += 5.0
    return write_csv_log(eps, tmp_path_factory.mktemp("faulty") / "log.csv")


def test_score_json_breaks_alarms_down_by_gate_and_read_verdicts_keeps_them(
    osc_ckpt_dir, faulty_csv, tmp_path
):
    pytest.importorskip("mcap_ros2")
    from rapt.robot_io import read_verdicts
    from rapt.robot_io.score import score_log

    r = cli(
        "score", osc_ckpt_dir, faulty_csv, "-o", tmp_path / "s.mcap", "--json", tmp_path / "s.json"
    )
    assert r.returncode == 0, r.out
    summ = json.loads((tmp_path / "s.json").read_text())
    assert summ["anomalous_steps"] > 50
    gates = summ["gates"]
    assert sum(g["anomalous_steps"] for g in gates.values()) == summ["anomalous_steps"]
    assert sum(g["share_of_anomalous_steps"] for g in gates.values()) == pytest.approx(1.0)
    assert sum(g["events"] for g in gates.values()) == summ["alarm_events"] == len(summ["events"])
    longest = max(summ["events"], key=lambda e: e["duration_s"])
    assert longest["duration_s"] > 2.0 and longest["peak_risk"] == pytest.approx(summ["max_risk"])
    assert "anomalous steps by deciding gate" in r.out and "peak risk" in r.out
    got = read_verdicts(tmp_path / "s.mcap")
    verdicts = [v for seg in score_log(osc_ckpt_dir, faulty_csv).verdicts for v in seg]
    assert got["gate"].tolist() == [v.gate or "" for v in verdicts]
    assert [list(x) for x in got["triggered"]] == [list(v.triggered) for v in verdicts]
    assert got["data_quality"].tolist() == [v.data_quality or "" for v in verdicts]
    assert any(got["triggered"][got["is_anomaly"]])


def test_monitor_replay_prints_each_alarm_with_its_duration_and_peak(osc_ckpt_dir, faulty_csv):
    from rapt.robot_io.score import score_log

    events = score_log(osc_ckpt_dir, faulty_csv).events
    r = cli("monitor", osc_ckpt_dir, "--replay", faulty_csv)
    assert r.returncode == 0, r.out
    assert r.out.count("alarm at ") == min(len(events), 20)
    longest = max(events, key=lambda e: e.duration_s)
    assert f"peak risk {longest.peak_risk:.2f} at {longest.peak_s:.2f} s" in r.out


def test_drift_reports_the_scored_length_not_the_whole_log(osc_ckpt_dir, tmp_path):
    """--start 4 on a 12-s log scores 8 s less the warm-up: that is the length reported."""
    from rapt.robot_io.drift import drift_report
    from rapt.robot_io.score import load_log

    ckpt = Checkpoint.load(osc_ckpt_dir)
    log = write_csv_log(generate_oscillators(1, 12.0, seed=9), tmp_path / "log.csv")
    rep = drift_report(ckpt, load_log(log, ckpt, None, start_s=4.0), window_s=2.0)
    warm = ckpt.calibration.config.warmup_steps * 0.02
    assert rep["scored_s"] == pytest.approx(8.0 - warm, abs=0.021)
    assert rep["first_s"] == pytest.approx(4.0 + warm, abs=0.021)
    assert "no trend per hour: 7.9 s of scored log" in rep["trend_note"]
    r = cli("drift", osc_ckpt_dir, log, "--start", 4, "-o", tmp_path / "d")
    assert "7.9 s scored (395 steps between 4.10 and 11.98 s" in r.out


def test_an_unset_imu_orientation_gives_no_numpy_warning():
    """An all-zero quaternion (an IMU that publishes no orientation) has no gravity direction:
    NaN, without numpy's divide-by-zero RuntimeWarning in the user's output."""
    import warnings

    from rapt.robot_io.extract import gravity_from_quat

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(gravity_from_quat(np.zeros(4))).all()
        np.testing.assert_allclose(gravity_from_quat(np.array([1.0, 0, 0, 0])), [0, 0, -1])


def test_score_catches_a_frozen_channel_by_default_and_no_staleness_turns_it_off(
    osc_ckpt_dir, tmp_path
):
    """The staleness guard is on without a flag: a channel stuck from 3 s is a frozen input."""
    eps = generate_oscillators(1, 8.0, seed=52)
    eps.obs[0][150:, 1] = eps.obs[0][150, 1]
    log = write_csv_log(eps, tmp_path / "frozen.csv")
    on, off = tmp_path / "on.json", tmp_path / "off.json"
    assert cli("score", osc_ckpt_dir, log, "--json", on).returncode == 0
    assert cli("score", osc_ckpt_dir, log, "--json", off, "--no-staleness").returncode == 0
    flagged = lambda p: json.loads(p.read_text())["gates"].get(  # noqa: E731
        "data_quality", {}).get("anomalous_steps", 0)  # fmt: skip
    assert flagged(on) > 100 and flagged(off) == 0
    # the event says which channel froze, in the JSON and on the replay's alarm line
    name = eps.dim_names[1]
    frozen = [e for e in json.loads(on.read_text())["events"] if e["data_quality"]]
    assert frozen and f"channel {name!r} unchanged" in frozen[0]["data_quality"]
    r = cli("monitor", osc_ckpt_dir, "--replay", log)
    assert r.returncode == 0 and f"frozen input: channel {name!r}" in r.out
