"""CSV deploy logs, deployment calibration from logs (false alarms per hour), and the drift report."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rapt.calibrate.alarms import poisson_upper
from rapt.checkpoint import Checkpoint
from rapt.data.synthetic import generate_oscillators
from rapt.errors import ConfigError, DataError
from rapt.monitor.monitor import Monitor
from rapt.robot_io.calibrate_logs import calibrate_from_logs, load_logs, recalibration_config
from rapt.robot_io.csv_log import write_csv_log
from rapt.robot_io.drift import drift_report, write_drift
from rapt.robot_io.score import load_log, score_log

from .conftest import rapt


def test_csv_log_scores_like_the_episode(osc_ckpt_dir, tmp_path):
    """A CSV deploy log of an episode gives the same verdicts as streaming the episode itself."""
    eps = generate_oscillators(1, 6.0, "all", seed=21)
    p = write_csv_log(eps, tmp_path / "log.csv", t0=12.5)
    s = score_log(osc_ckpt_dir, p)
    got = s.verdicts[0]
    mon = Monitor.from_checkpoint(osc_ckpt_dir)
    ref = [mon.step(eps.obs[0][t], eps.actions[0][t]) for t in range(eps.obs[0].shape[0])]
    assert len(got) == len(ref)
    assert [v.is_anomaly for v in got] == [v.is_anomaly for v in ref]
    np.testing.assert_allclose([v.risk for v in got], [v.risk for v in ref], rtol=1e-5)


def test_csv_missing_column_and_blank_cells(osc_ckpt_dir, tmp_path):
    """A missing column is named; blank cells become a reported gap, not a guessed value."""
    eps = generate_oscillators(1, 6.0, seed=22)
    p = write_csv_log(eps, tmp_path / "log.csv")
    lines = p.read_text().splitlines()
    header = lines[0].split(",")
    (tmp_path / "nocol.csv").write_text("\n".join(",".join(r.split(",")[:-1]) for r in lines))
    with pytest.raises(DataError, match=f"missing column.*{header[-1]}"):
        score_log(osc_ckpt_dir, tmp_path / "nocol.csv")
    rows = [r.split(",") for r in lines[1:]]
    for r in rows[100:120]:  # 0.4 s without observations
        r[1] = ""
    (tmp_path / "holes.csv").write_text("\n".join([lines[0]] + [",".join(r) for r in rows]))
    res = load_log(tmp_path / "holes.csv", Checkpoint.load(osc_ckpt_dir), None)
    assert len(res.gaps) == 1 and len(res.episodes) == 2
    assert res.episodes.n_steps == eps.n_steps - 20


def test_poisson_bound_rule_of_three():
    """No event in H hours bounds the rate by -ln(0.05)/H; more events raise the bound."""
    assert poisson_upper(0, 2.0) == pytest.approx(-math.log(0.05) / 2.0, rel=1e-6)
    assert poisson_upper(3, 1.0) == pytest.approx(7.754, abs=1e-3)  # chi2(0.95, 8) / 2


def test_calibrate_from_logs_reports_alarms_per_hour(osc_ckpt_dir, tmp_path):
    """Two minutes of CSV logs: cross-validated alarms per hour, its bound and a too-short warning."""
    ckpt = Checkpoint.load(osc_ckpt_dir)
    eps = generate_oscillators(6, 20.0, seed=23)
    logs = [write_csv_log(eps, tmp_path / f"run{i}.csv", episode=i) for i in range(len(eps))]
    nominal = load_logs(logs, ckpt, None)
    cfg = recalibration_config(ckpt, target_per_hour=1.0)[0]
    new, rep = calibrate_from_logs(ckpt, nominal, cfg, chunk_s=10.0)
    assert rep.minutes == pytest.approx(2.0, abs=0.01) and rep.chunks == 12
    assert rep.rate.per_hour == pytest.approx(rep.rate.events / (2 / 60))
    assert rep.rate.upper_bound >= poisson_upper(0, 2 / 60) - 1e-9
    assert "cannot show at most 1 false alarm" in rep.warning and "3.0 h" in rep.warning
    assert new.calibration.report.deployment == rep
    # refitted on the logs, not the old data (a per-hour calibration holds some of them out)
    assert new.calibration.report.source == nominal.source
    assert 0 < new.calibration.report.n_steps <= nominal.n_steps
    # a lenient target that two minutes can support gives no short-data warning
    lenient = recalibration_config(ckpt, target_per_hour=500.0)[0]
    _, rep2 = calibrate_from_logs(ckpt, nominal, lenient, chunk_s=10.0)
    assert rep2.hours_needed < 2 / 60
    assert "cannot show" not in (rep2.warning or "")


def test_cross_validation_counts_a_fault_no_fold_was_fitted_on(osc_ckpt_dir):
    """Each block of pieces is scored by gates fitted on the others: a faulty piece at the end
    of the logs (a block of its own) alarms, more than the nominal pieces do, and the report's
    count is the sum over the pieces."""
    from rapt.data import Episodes
    from rapt.monitor.calibrate import cross_validate
    from rapt.monitor.scorer import Scorer
    from rapt.robot_io.calibrate_logs import chunk_episodes, recalibration_config

    ckpt = Checkpoint.load(osc_ckpt_dir)
    nom = generate_oscillators(6, 20.0, seed=24)
    obs = nom.obs[0][:500].copy()  # one 10-s piece, a channel offset by 10 standard deviations
    obs[:, 0] += 10.0 * float(np.std(np.concatenate(nom.obs)[:, 0]))
    faulty = Episodes([obs], nom.dim_names, [nom.actions[0][:500]], nom.action_names, nom.dt)
    logs = Episodes.concat([nom, faulty])
    traces = Scorer(ckpt).score_episodes(chunk_episodes(logs, 500))
    cv = cross_validate(ckpt, traces, recalibration_config(ckpt)[0])
    assert cv.folds == 10 and len(cv.piece_events) == 13
    assert cv.piece_events[-1] >= 1
    assert cv.piece_events[-1] > np.median(cv.piece_events[:-1])
    assert sum(cv.piece_events) == cv.rate.events
    _, report = calibrate_from_logs(ckpt, logs, chunk_s=10.0)
    assert report.rate.events == cv.rate.events


def test_drift_report_finds_the_drifting_body_part(g1_ckpt_dir, g1_nominal, tmp_path):
    """A slow bias on the leg joint readings shows as legs drifting; arms stay near calibration."""
    ckpt = Checkpoint.load(g1_ckpt_dir)
    from rapt.robot_io.unitree import export_lowstate_mcap

    eps = g1_nominal.select([0, 1, 2])
    legs = [
        i for i, n in enumerate(eps.dim_names) if n.startswith("q_") and ("hip" in n or "knee" in n)
    ]
    bias = np.linspace(0.0, 0.3, eps.n_steps, dtype=np.float32)  # grows over the deployment
    drifted, k = [], 0
    for o in eps.obs:
        o = o.copy()
        o[:, legs] += bias[k : k + o.shape[0], None]
        k += o.shape[0]
        drifted.append(o)
    eps.obs = drifted
    p = export_lowstate_mcap(eps, tmp_path / "drift.mcap", gap_s=0.5)
    log = load_log(p, ckpt, "g1")
    rep = drift_report(ckpt, log, window_s=2.0, drift_level=0.2, min_trend_s=5.0)
    g = rep["groups"]  # the checkpoint's declared body parts, subdivided by channel role
    lp, ap = g["left_leg/joint_pos"], g["left_arm/joint_pos"]
    assert lp["dims"] == 6 and g["left_leg"]["dims"] == 18  # q, dq and last action of 6 joints
    assert lp["last_relative"] > lp["relative"][0] + 0.1  # it grows with the bias
    assert lp["last_relative"] > ap["last_relative"] + 0.1
    assert lp["trend_per_hour"] > 0 and "left_leg/joint_pos" in rep["drifting_groups"]
    assert "right_leg/joint_pos" in rep["drifting_groups"]
    assert "left_arm/joint_pos" not in rep["drifting_groups"]
    # 13 s of log: no trend per hour by default
    assert drift_report(ckpt, log, window_s=2.0)["groups"]["left_leg"]["trend_per_hour"] is None
    paths = write_drift(rep, tmp_path / "out")
    assert json.loads(paths[0].read_text())["groups"]["left_leg/joint_pos"]["dims"] == 6
    assert (tmp_path / "out" / "drift.png").stat().st_size > 1000


def test_cli_calibrate_logs_drift_and_replay(osc_ckpt_dir, tmp_path):
    """calibrate-logs, drift and monitor --replay run end to end on CSV logs."""
    eps = generate_oscillators(2, 20.0, seed=26)
    logs = [write_csv_log(eps, tmp_path / f"r{i}.csv", episode=i) for i in range(2)]
    r = rapt(
        "calibrate-logs",
        osc_ckpt_dir,
        *logs,
        "--out",
        tmp_path / "ck",
        "--json",
        tmp_path / "c.json",
    )
    assert r.returncode == 0, r.stderr
    assert "per hour cross-validated" in r.stdout and "warning" in r.stdout
    assert json.loads((tmp_path / "c.json").read_text())["chunks"] == 4
    r = rapt("drift", tmp_path / "ck", logs[0], "--out", tmp_path / "d", "--window-s", 5)
    assert r.returncode == 0, r.stderr and (tmp_path / "d" / "drift.json").exists()
    args = ["monitor", tmp_path / "ck", "--replay", logs[1]]
    try:
        import rerun  # noqa: F401

        args += ["--rerun", "--save-rrd", tmp_path / "replay.rrd"]
    except ImportError:
        pass
    r = rapt(*args)
    out = " ".join(r.stdout.split())
    assert r.returncode == 0 and "alarm event(s)," in out and "in 20.0 s scored" in out, r.stderr
    if "--rerun" in args:
        assert (tmp_path / "replay.rrd").stat().st_size > 1000


def test_csv_deploy_logs_become_training_episodes(tmp_path):
    """Two CSV logs (no mapping): names from the header, rate from the rows, 5-s pieces."""
    from rapt.robot_io.train_logs import episodes_from_logs, is_log

    eps = generate_oscillators(2, 12.0, seed=3)
    logs = [write_csv_log(eps, tmp_path / f"log{i}.csv", episode=i, t0=100.0) for i in range(2)]
    assert all(is_log(p) for p in logs)
    got = episodes_from_logs(logs, None, chunk_s=5.0, start_s=1.0)
    e = got.episodes
    assert e.dim_names == eps.dim_names and e.action_names == eps.action_names
    assert e.dt == pytest.approx(eps.dt)
    # 11 s per log from 1 s: pieces of 5, 6 s (the 1-s remainder joins the piece before it)
    assert [round(x.shape[0] * e.dt) for x in e.obs] == [5, 6, 5, 6]
    assert [m["start_s"] for m in e.meta] == pytest.approx([1.0, 6.0, 1.0, 6.0])
    np.testing.assert_allclose(e.obs[1][0], eps.obs[0][int(round(6.0 / eps.dt))], rtol=1e-6)


def test_calibrate_from_logs_keeps_the_existing_gate_config(osc_ckpt_dir, tmp_path):
    """With no config, a recalibration keeps range off and persistence 2/3 from the checkpoint."""
    from rapt.calibrate.gates import GateConfig
    from rapt.monitor.calibrate import calibrate_checkpoint

    eps = generate_oscillators(4, 10.0, seed=27)
    ckpt = Checkpoint.load(osc_ckpt_dir)
    chosen = GateConfig(mode="envelope", use_range=False, persistence_k=2, persistence_n=3)
    ckpt, _ = calibrate_checkpoint(ckpt, eps, chosen)
    logs = [write_csv_log(eps, tmp_path / f"r{i}.csv", episode=i) for i in range(2)]
    new, _ = calibrate_from_logs(ckpt, load_logs(logs, ckpt, None), chunk_s=5.0)
    assert new.calibration.config == chosen
    cfg, changed = recalibration_config(ckpt, k_local=7.0, use_range=None)
    assert (cfg.k_local, cfg.use_range, changed) == (7.0, False, ["k_local"])
    with pytest.raises(ConfigError, match=r"gate option\(s\) \['k_lokal'\]"):
        recalibration_config(ckpt, k_lokal=1.0)
