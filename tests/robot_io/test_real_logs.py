"""Two real ROS 1 bags (Clearpath Jackal and Husky) end to end: decode, train, calibrate, score.

The bags are read from ``../shared/data/real_logs/`` beside the repository (or
``$RAPT_REAL_LOGS``) and never copied into it; without them these tests are skipped.
Faults are injected into a copy of the decoded Jackal IMU stream.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest


def cli(*args):
    """Run a rapt command in this process (the other robot tests run the CLI in a subprocess)."""
    from typer.testing import CliRunner

    from rapt.cli.main import app

    r = CliRunner().invoke(app, [str(a) for a in args])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    # the fields of a CompletedProcess; the runner mixes stderr into the output
    return SimpleNamespace(returncode=r.exit_code, stdout=r.output, stderr="")


pytest.importorskip("rosbags")

REAL = Path(
    os.environ.get(
        "RAPT_REAL_LOGS", Path(__file__).resolve().parents[2].parent / "shared/data/real_logs"
    )
)
JACKAL, HUSKY = REAL / "jackal_test2.bag", REAL / "husky_test1.bag"
if not JACKAL.is_file():
    pytest.skip(f"real logs not found in {REAL} (set RAPT_REAL_LOGS)", allow_module_level=True)

# the Jackal's IMU (gyro, gravity from the orientation quaternion) and its wheel odometry; a
# declared tilt limit and speed limits are the range gate's envelope for those channels
JACKAL_MAPPING = (Path(__file__).resolve().parents[2] / "examples/mappings/jackal.yaml").read_text()
TRAIN_END_S = 40.0
FAULT_ONSET_S = 50.0


@pytest.fixture(scope="module")
def jackal_yaml(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("map") / "jackal.yaml"
    p.write_text(JACKAL_MAPPING)
    return p


@pytest.fixture(scope="module")
def jackal_trained(jackal_yaml, tmp_path_factory):
    """'rapt train' on the first 40 s of the Jackal log (5-s pieces)."""
    out = tmp_path_factory.mktemp("jackal") / "ckpt"
    r = cli(
        "train", JACKAL, "-m", jackal_yaml, "--end", TRAIN_END_S, "--chunk-s", 5,
        "--preset", "tiny", "--max-updates", 200, "--window", 32, "--seed", 0, "-o", out,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r.stdout


@pytest.fixture(scope="module")
def jackal_ckpt(jackal_trained, jackal_yaml, tmp_path_factory):
    """The trained monitor recalibrated on the same 40 s with 'rapt calibrate-logs'."""
    out = tmp_path_factory.mktemp("jackal_cal") / "ckpt"
    rep = out.parent / "cal.json"
    r = cli(
        "calibrate-logs", jackal_trained[0], JACKAL, "-m", jackal_yaml, "--end", TRAIN_END_S,
        "--mode", "envelope", "--persistence", "3/5", "--chunk-s", 5, "--out", out, "--json", rep,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    return out, json.loads(rep.read_text()), r.stdout


@pytest.fixture(scope="module")
def jackal_streams(jackal_yaml):
    from rapt.robot_io.extract import read_streams
    from rapt.robot_io.mapping import load_mapping

    m = load_mapping(jackal_yaml)
    return m, read_streams(JACKAL, m)


def test_standard_imu_messages_map_to_their_components(jackal_yaml):
    """angular_velocity (Vector3) gives x, y, z; orientation (Quaternion) converts to gravity."""
    from rapt.robot_io.extract import read_streams
    from rapt.robot_io.mapping import mapping_from_dict
    from rapt.robot_io.rosbag_reader import iter_rosbag

    m = mapping_from_dict(
        {
            "observation": [
                {"names": "w_{axis}", "topic": "/imu/data", "field": "angular_velocity"},
                {
                    "names": "g_{axis}",
                    "topic": "/imu/data",
                    "field": "orientation",
                    "convert": "gravity_from_quat_xyzw",
                },
                {
                    "names": "h_{axis}",
                    "topic": "/imu/data",
                    "convert": "gravity_from_quat_xyzw",
                    "fields": ["orientation.x", "orientation.y", "orientation.z", "orientation.w"],
                },
                {
                    "names": "twist_{axis}",
                    "topic": "/jackal_velocity_controller/odom",
                    "field": "twist.twist.angular",
                },
            ]
        }  # fmt: skip
    )
    gyro, grav, grav4, twist = read_streams(JACKAL, m)
    _, _, _, msg = next(iter_rosbag(JACKAL, ["/imu/data"]))
    av, q = msg.angular_velocity, msg.orientation
    np.testing.assert_allclose(gyro.values[0], [av.x, av.y, av.z])
    np.testing.assert_allclose(grav.values, grav4.values)
    np.testing.assert_allclose(np.linalg.norm(grav.values, axis=1), 1.0, atol=1e-9)
    # R(q)^T (0, 0, -1) by hand for the first message
    w, x, y, z = q.w, q.x, q.y, q.z
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip
    np.testing.assert_allclose(grav.values[0], r.T @ [0, 0, -1], atol=1e-9)
    assert twist.values.shape == (3060, 3)
    assert gyro.clock == "header.stamp"  # the message's stamp, not the recorder's time


def test_header_stamps_are_the_default_clock_and_resampling_is_reported(jackal_yaml):
    """Jackal at 50 Hz: 0 gaps on header stamps; the Husky's 30 Hz IMU repeats ~40 % of ticks."""
    from rapt.robot_io.mapping import mapping_from_dict
    from rapt.robot_io.score import read_log

    res, _ = read_log(JACKAL, jackal_yaml)
    assert not res.gaps and set(res.clocks.values()) == {"header.stamp"}
    assert all(u["duplicated_fraction"] < 0.01 for u in res.sources.values())
    res_log, _ = read_log(JACKAL, mapping_from_dict({**_yaml(jackal_yaml), "clock": "log"}))
    assert set(res_log.clocks.values()) == {"log"}
    husky = {
        "rate_hz": 50,
        "observation": [
            {"names": "w_{axis}", "topic": "/imu/data", "field": "angular_velocity"},
            {
                "names": ["v", "wz"],
                "topic": "/husky_velocity_controller/odom",
                "fields": ["twist.twist.linear.x", "twist.twist.angular.z"],
            },
        ],  # fmt: skip
        "max_gap_ms": 250,  # the odometry comes at 10 Hz
    }
    res, _ = read_log(HUSKY, husky, end_s=60)
    imu = next(u for u in res.sources.values() if u["topic"] == "/imu/data")
    assert imu["rate_hz"] == pytest.approx(30.0, abs=0.5)
    assert imu["duplicated_fraction"] == pytest.approx(0.4, abs=0.03)
    assert imu["dropped_fraction"] < 0.01


def _yaml(path):
    import yaml

    return yaml.safe_load(Path(path).read_text())


def test_time_window_counts_seconds_from_the_log_start(jackal_yaml):
    """--start 10 --end 30 keeps 20 s of ticks that start 10 s after the first message."""
    from rapt.robot_io.score import read_log

    res, _ = read_log(JACKAL, jackal_yaml, start_s=10, end_s=30)
    assert res.seconds(res.t0_ns) == pytest.approx(10.0, abs=0.021)
    assert res.episodes.n_steps == pytest.approx(1000, abs=2)
    assert res.episodes.meta[0]["start_s"] == pytest.approx(10.0, abs=0.021)


def test_train_from_one_log_chunks_it_and_reports_the_split_in_log_time(jackal_trained):
    """40 s of one log become 8 pieces of 5 s; the split is in seconds; the schema is attached."""
    from rapt.checkpoint import Checkpoint

    out, stdout = jackal_trained
    assert "8 nominal episodes (2000 steps)" in stdout
    assert (
        "split: train 30 s (6 pieces), validation 5 s (1), calibration 5 s (1; from"
        in " ".join(stdout.split())
    )
    schema = Checkpoint.load(out).channel_schema()
    assert [c.role for c in schema.channels] == ["gyro"] * 3 + ["gravity"] * 3 + ["command"] * 2
    assert schema.groups() == {"imu": [0, 1, 2, 3, 4, 5], "base": [6, 7]}
    assert schema["grav_z"].lo == -1.05 and schema["odom_wz"].hi == 4.0
    assert schema["gyro_x"].lo is None and schema["gyro_x"].unit == "rad/s"


def test_calibrate_logs_keeps_the_gate_settings_it_is_not_given(jackal_ckpt, jackal_yaml, tmp_path):
    """A recalibration without gate options keeps range off and persistence 3/5 from before."""
    from rapt.calibrate.gates import Calibration
    from rapt.checkpoint import Checkpoint

    ck = tmp_path / "ck"
    shutil.copytree(jackal_ckpt[0], ck)
    r = cli("calibrate-logs", ck, JACKAL, "-m", jackal_yaml, "--end", 40, "--no-range",
             "--chunk-s", 5)  # fmt: skip
    assert r.returncode == 0, r.stderr
    cfg = Calibration.from_dict(Checkpoint.load(ck).calibration).config
    assert (cfg.use_range, cfg.persistence_k, cfg.persistence_n, cfg.mode) == (
        False,
        3,
        5,
        "envelope",
    )
    r = cli("calibrate-logs", ck, JACKAL, "-m", jackal_yaml, "--end", 40, "--chunk-s", 5)
    assert r.returncode == 0, r.stderr
    assert "(kept)" in r.stdout
    cfg = Calibration.from_dict(Checkpoint.load(ck).calibration).config
    assert (cfg.use_range, cfg.persistence_k, cfg.persistence_n, cfg.mode) == (
        False,
        3,
        5,
        "envelope",
    )
    r = cli("calibrate-logs", ck, JACKAL, "-m", jackal_yaml, "--persistence", "3")
    assert r.returncode != 0 and "write K/N" in r.stderr + r.stdout
    r = cli("calibrate-logs", ck, JACKAL, "-m", jackal_yaml, "--target-far", 0.01)
    assert r.returncode != 0 and "only acts in target_far mode" in " ".join(r.stdout.split())


def test_calibrate_from_logs_applies_every_gate_option(jackal_trained, jackal_yaml, tmp_path):
    """'calibrate --from-logs --no-range --persistence 3/5 --warmup 7 --latch' stores all of them;
    a recalibration without options keeps them."""
    from rapt.checkpoint import Checkpoint

    out = tmp_path / "ck"
    r = cli(
        "calibrate", jackal_trained[0], JACKAL, "--from-logs", "-m", jackal_yaml, "--end", 40,
        "--mode", "envelope", "--no-range", "--persistence", "3/5", "--warmup", 7, "--latch",
        "--k-local", 6, "--out", out,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    cfg = Checkpoint.load(out).calibration.config
    assert (cfg.use_range, cfg.persistence_k, cfg.persistence_n, cfg.warmup_steps, cfg.latch,
            cfg.k_local, cfg.mode) == (False, 3, 5, 7, True, 6.0, "envelope")  # fmt: skip
    # a log is found from its file type: --from-logs is optional, the gates set above are kept
    r = cli("calibrate", out, JACKAL, "-m", jackal_yaml, "--end", 40, "--out", tmp_path / "x")
    assert r.returncode == 0, r.stdout + r.stderr
    again = Checkpoint.load(tmp_path / "x").calibration
    assert again.config == cfg and again.report.deployment is not None


def test_score_drift_and_monitor_on_the_whole_log(jackal_ckpt, jackal_yaml, tmp_path):
    """score writes an annotated MCAP with one verdict per tick; drift and monitor agree with it."""
    from rapt.robot_io import read_verdicts

    ck = jackal_ckpt[0]
    ann, summ = tmp_path / "ann.mcap", tmp_path / "s.json"
    r = cli("score", ck, JACKAL, "-m", jackal_yaml, "-o", ann, "--json", summ)
    assert r.returncode == 0, r.stderr
    s = json.loads(summ.read_text())
    assert s["gaps"] == 0 and s["clocks"]["/imu/data"] == "header.stamp"
    assert s["steps"] == pytest.approx(61.2 * 50, abs=5)
    v = read_verdicts(ann)
    assert len(v["risk"]) == s["steps"]
    # the bag's own messages are in the annotated MCAP (ROS 2 CDR) and decode to the same values
    from rapt.robot_io.extract import read_streams
    from rapt.robot_io.mapping import load_mapping

    m = load_mapping(jackal_yaml)
    for a, b in zip(read_streams(ann, m), read_streams(JACKAL, m), strict=True):
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.values, b.values)
    assert int(np.sum(v["is_anomaly"])) == s["anomalous_steps"]
    r = cli("drift", ck, JACKAL, "-m", jackal_yaml, "-o", tmp_path / "drift")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "drift" / "drift.json").read_text())
    assert d["anomalous_fraction"] == pytest.approx(s["anomalous_fraction"], abs=1e-9)
    assert set(d["groups"]) >= {"imu", "imu/gyro", "imu/gravity", "base"}
    r = cli("drift", ck, JACKAL, "-m", jackal_yaml, "--end", 30, "-o", tmp_path / "d30")
    d30 = json.loads((tmp_path / "d30" / "drift.json").read_text())
    assert d30["groups"]["imu"]["trend_per_hour"] is None and "no trend" in d30["trend_note"]
    r = cli("monitor", ck, "--replay", JACKAL, "-m", jackal_yaml, "--start", 45)
    assert r.returncode == 0, r.stderr
    last = " ".join(r.stdout.split())
    assert "steps anomalous" in last and "from 45.00 s" in last
    for line in r.stdout.splitlines():  # alarm times are log times, not segment times
        if line.startswith("alarm at "):
            assert float(line.split("alarm at ")[1].split(" s")[0]) >= 45.0


def _detect(ckpt_dir, mapping, streams, start_s):
    """Resample decoded streams and stream them through the monitor; (times s, is_anomaly, gates)."""
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.monitor import Monitor
    from rapt.robot_io.resample import resample
    from rapt.robot_io.score import stream_verdicts

    ck = Checkpoint.load(ckpt_dir)
    res = resample(streams, mapping, ck.dt, order=(ck.dim_names, None), start_s=start_s)
    verdicts = stream_verdicts(Monitor.from_checkpoint(ckpt_dir, check_staleness=True), res)
    t = np.concatenate([res.seconds(x) for x in res.tick_ns])
    flags = np.array([v.is_anomaly for seg in verdicts for v in seg])
    gates = np.array([str(v.gate) for seg in verdicts for v in seg])
    return t, flags, gates


def _events(flags: np.ndarray) -> int:
    return int(flags[0] + np.sum(flags[1:] & ~flags[:-1])) if flags.size else 0


@pytest.mark.parametrize("fault", ["gyro_bias", "frozen_gyro"])
def test_injected_imu_fault_is_detected_and_nominal_stays_within_the_bound(
    fault, jackal_ckpt, jackal_streams
):
    """A 0.3 rad/s roll-rate bias or a frozen gyro from 50 s is caught within 0.2 s; before it
    the held-out nominal log raises no more alarms than calibrate-logs' upper bound allows."""
    ck, report, _ = jackal_ckpt
    mapping, streams = jackal_streams
    faulty = copy.deepcopy(streams)
    imu = faulty[0]  # gyro_{x,y,z} from /imu/data
    t0 = min(int(s.times[0]) for s in streams)
    on = (imu.times - t0) / 1e9 >= FAULT_ONSET_S
    if fault == "gyro_bias":
        imu.values[on, 0] += 0.3
    else:  # the driver keeps republishing its last reading
        imu.values[on] = imu.values[np.argmax(on) - 1]
    t, flags, gates = _detect(ck, mapping, faulty, start_s=TRAIN_END_S)
    after = t >= FAULT_ONSET_S
    first = t[after][np.argmax(flags[after])]
    assert flags[after].any() and first - FAULT_ONSET_S <= 0.2, (fault, first)
    assert flags[after].mean() > 0.5
    expected_gate = "range" if fault == "gyro_bias" else "data_quality"
    assert expected_gate in set(gates[after & flags])
    # nominal remainder: 40-50 s of the log that neither training nor calibration saw
    nominal = flags[~after]
    hours = nominal.size * 0.02 / 3600
    assert _events(nominal) <= report["false_alarms_per_hour_upper"] * hours
    assert nominal.mean() < 0.05


def test_bad_input_names_the_entry_the_value_and_the_fix(jackal_yaml, tmp_path):
    """A misspelt field, a window past the end, log options on episode files: clear errors."""
    from rapt.errors import ConfigError, DataError
    from rapt.robot_io.score import read_log

    bad = {"rate_hz": 50, "observation": [{"names": "w_{axis}", "topic": "/imu/data",
                                           "field": "angular_velocty"}]}  # fmt: skip
    with pytest.raises(DataError) as e:
        read_log(JACKAL, bad)
    msg = str(e.value)
    assert "observation[0]: topic /imu/data (sensor_msgs/msg/Imu)" in msg
    assert (
        "no field 'angular_velocty'" in msg
        and "'angular_velocity'" in msg
        and "fix 'field:'" in msg
    )
    with pytest.raises(DataError, match=r"no time when every source has data in the window \[70.0"):
        read_log(JACKAL, jackal_yaml, start_s=70)
    r = cli("train", tmp_path / "eps.npz", "--start", 1, "-o", tmp_path / "ck")
    assert r.returncode != 0 and "--start, --end and --chunk-s apply to robot logs" in r.stdout
    with pytest.raises(ConfigError, match="no rate_hz; add 'rate_hz: 50'"):
        read_log(JACKAL, {k: v for k, v in bad.items() if k != "rate_hz"})
