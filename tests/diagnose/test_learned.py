"""The learned diagnosis on a tiny fault library built here from constructed walking logs.

Eight causes are injected the way the simulator's faults act on the readings (a frozen joint,
noise, a bias, scaled velocities, swapped knees, replayed readings, a rotated IMU frame, a limp
joint); each episode gets its own seed, onset, detection delay and severity.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from rapt.diagnose import diagnose
from rapt.diagnose.classifier import DiagnosisModel, TrainConfig, fit
from rapt.diagnose.evaluate import model_rankings, rubric_rankings, scores
from rapt.diagnose.features import NEVER_READ, READS, evidence_features, feature_matrix
from rapt.diagnose.library import Split, load_split, save_split
from rapt.errors import CheckpointError
from rapt.explain.physical import physical_checks

CAUSES = ("frozen_sensor", "sensor_noise", "sensor_bias", "sensor_scaling", "swapped_channels",
          "observation_latency", "imu_frame", "motor_failure")  # fmt: skip


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def _faulted(walklog, cause: str, seed: int):
    """(obs, names, actions, action_names, onset, detection) of one walk with ``cause``."""
    obs, names, actions, anames = walklog.walk(seed)
    rng = np.random.default_rng(1000 + seed)
    o = int(rng.integers(330, 460))
    s = rng.uniform(0.2, 1.0)  # severity
    col = {n: j for j, n in enumerate(names)}
    q = [col[n] for n in names if n.startswith("q_")]
    dq = [col[n] for n in names if n.startswith("dq_")]
    leg = ["q_left_hip_pitch", "q_right_hip_pitch", "q_left_knee", "q_right_knee"]
    j = col[leg[rng.integers(len(leg))]]
    if cause == "frozen_sensor":
        obs[o:, j] = obs[o - 1, j]
    elif cause == "sensor_noise":
        obs[o:, q] += rng.normal(0, 0.02 + 0.06 * s, (len(obs) - o, len(q)))
        obs[o:, dq] += rng.normal(0, 0.3 + 1.5 * s, (len(obs) - o, len(dq)))
    elif cause == "sensor_bias":
        obs[o:, j] += rng.choice([-1, 1]) * (0.05 + 0.2 * s)
    elif cause == "sensor_scaling":
        obs[o:, dq] *= rng.choice([0.3 + 0.4 * (1 - s), 1.5 + 1.5 * s])
    elif cause == "swapped_channels":
        a, b = col["q_left_knee"], col["q_right_knee"]
        obs[o:, [a, b]] = obs[o:, [b, a]]
    elif cause == "observation_latency":
        k = int(2 + 5 * s)
        sensors = [c for n, c in col.items() if not n.startswith(("cmd_", "act_"))]
        obs[o:, sensors] = obs[o - k : len(obs) - k, sensors].copy()
    elif cause == "imu_frame":
        g = [col[f"proj_grav_{c}"] for c in "xyz"]
        obs[o:, g] = obs[o:, g] @ _rot(rng.normal(size=3), 3 + 20 * s).T
    elif cause == "motor_failure":
        jv = col["dq_" + names[j][2:]]
        obs[o:, j] = obs[o, j] + np.cumsum(rng.normal(0, 0.002, len(obs) - o))
        obs[o:, jv] = rng.uniform(-0.1, 0.1, len(obs) - o)
    return obs, names, actions, anames, o, o + int(rng.integers(2, 12))


def _evidence(walklog, cause: str, seed: int) -> dict:
    obs, names, actions, anames, onset, det = _faulted(walklog, cause, seed)
    dt = walklog.DT
    return {
        "detection": {"step": det, "time_from_start_s": det * dt, "persistence": 1.0,
                      "peak_risk": 3.0, "gates": {"local": [], "range": [], "global": True}},
        "episode": {"steps": len(obs), "dt": dt, "n_dims": len(names)},
        "saliency": {"group_shares": {"legs": 0.4, "imu": 0.2, "actions": 0.3, "arms": 0.1},
                     "onset_before_detection_s": (det - onset) * dt},
        "signatures": [],
        "concentration": 0.1,
        "checks": physical_checks(obs, walklog.schema(names), actions, anames, dt, det, onset),
        "context": {"task": "velocity", "fell": False},
        "ground_truth": {"fault": cause, "onset": onset, "label": 1},
    }  # fmt: skip


@pytest.fixture(scope="module")
def tiny(walklog):
    """Train on seeds 0..3 per cause, hold out seeds 100..102."""
    train = [(c, _evidence(walklog, c, s)) for c in CAUSES for s in range(4)]
    test = [(c, _evidence(walklog, c, 100 + s)) for c in CAUSES for s in range(3)]
    return train, test


def _split(pairs) -> Split:
    X, names = feature_matrix([e for _, e in pairs])
    rows = [{"label": c, "fault_params": {"severity": 0.5}} for c, _ in pairs]
    return Split(X, names, [c for c, _ in pairs], rows)


@pytest.fixture(scope="module")
def model(tiny):
    train = _split(tiny[0])
    return fit(train.X, train.labels, train.feature_names,
               cfg=TrainConfig(max_iter=40, min_samples_leaf=2))  # fmt: skip


def test_trained_model_ranks_held_out_causes_far_above_chance(model, tiny):
    """On held-out walks the true cause is top-3 far more often than chance (3/8) and top-1
    far more often than 1/8."""
    test = _split(tiny[1])
    res = scores(model_rankings(model, test.X, test.feature_names), test.labels)
    assert res["n"] == 24
    assert res["top3"] >= 0.75 and res["top1"] >= 0.5, res


def test_rubric_ranking_comes_from_its_feature_columns(tiny):
    """The rubric's ranking recovered from the features equals offline_rank on the evidence."""
    from rapt.diagnose.offline import offline_rank

    test = _split(tiny[1])
    from_features = rubric_rankings(test.X, test.feature_names)
    direct = [[r["key"] for r in offline_rank(e)] for _, e in tiny[1]]
    agree = np.mean([a[0] == b[0] for a, b in zip(from_features, direct, strict=True)])
    assert agree == 1.0


def test_features_never_read_labels_or_simulator_fields(tiny):
    """Changing the ground truth, the context (fall flags) or adding simulator-only fields
    leaves every feature unchanged; no feature is named after one."""
    _, ev = tiny[1][0]
    base = evidence_features(ev)
    poisoned = {**ev, "ground_truth": {"fault": "push", "onset": 0, "label": 0},
                "context": {"task": "dance", "fell": True, "fall_step": 1},
                "fault_params": {"severity": 1.0}, "obs_clean": [[0.0]]}  # fmt: skip
    again = evidence_features(poisoned)
    assert list(again) == list(base)
    assert all((math.isnan(a) and math.isnan(b)) or a == b
               for a, b in zip(base.values(), again.values(), strict=True))  # fmt: skip
    assert not set(READS) & set(NEVER_READ)
    assert not [n for n in base if any(w in n for w in NEVER_READ)]


def test_reasons_name_the_features_behind_each_cause(model, tiny):
    """Every ranked cause carries readable reasons; a swap is explained by the swap check."""
    _, ev = next(p for p in tiny[1] if p[0] == "swapped_channels")
    ranked = model.rank(evidence_features(ev))
    assert len(ranked) == 3 and all(0.0 <= p <= 1.0 for _, p, _ in ranked)
    assert sum(p for _, p, _ in model.rank(evidence_features(ev), top=99)) == pytest.approx(1.0)
    key, _, why = ranked[0]
    assert key == "swapped_channels" and why and "typical of this cause" in why[0]


def test_saved_model_loads_without_pickle_and_ranks_the_same(model, tiny, tmp_path):
    """Round trip through the skops file: same probabilities; the manifest lists both files."""
    model.save(tmp_path / "m")
    again = DiagnosisModel.load(tmp_path / "m")
    X = _split(tiny[1]).X
    np.testing.assert_allclose(again.predict_proba(X), model.predict_proba(X), rtol=1e-6)
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text())
    assert set(manifest["files"]) == {"model.json", "trees.skops"}


@pytest.mark.parametrize("target", ["trees.skops", "model.json"])
def test_tampered_model_is_refused(model, tmp_path, target):
    """A flipped byte in either file fails the SHA-256 check before anything is read."""
    d = model.save(tmp_path / "m")
    data = bytearray((d / target).read_bytes())
    data[len(data) // 2] ^= 0x01
    (d / target).write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="SHA-256"):
        DiagnosisModel.load(d)


def test_model_without_manifest_or_with_foreign_format_is_refused(model, tmp_path):
    """No manifest, or another format string: a clear error naming the fix."""
    d = model.save(tmp_path / "m")
    manifest = json.loads((d / "manifest.json").read_text())
    (d / "manifest.json").write_text(json.dumps({**manifest, "format": "other/9"}))
    with pytest.raises(CheckpointError, match="retrain"):
        DiagnosisModel.load(d)
    (d / "manifest.json").unlink()
    with pytest.raises(CheckpointError, match="manifest"):
        DiagnosisModel.load(d)


def test_diagnose_uses_a_given_model_and_keeps_reasons(model, tiny, tmp_path):
    """diagnose(model=DIR) ranks with the learned model: probabilities and reasons per cause."""
    d = model.save(tmp_path / "m")
    c, ev = tiny[1][0]
    res = diagnose(ev, model=d)
    assert res["classifier"] == "learned" and len(res["ranking"]) == 3
    assert all("probability" in r and r["reasoning"] for r in res["ranking"])
    assert diagnose(ev, model=None)["classifier"] == "rubric"


def test_cli_train_and_evaluate_on_a_tiny_library(tiny, tmp_path):
    """`rapt diagnose train` then `rapt diagnose evaluate` in a subprocess: a model directory and
    a table with the top-1 / top-3 of both the model and the rubric."""
    lib = tmp_path / "lib"
    save_split(lib, "train", _split(tiny[0]))
    save_split(lib, "val", _split(tiny[1][:8]))
    save_split(lib, "test", _split(tiny[1]))
    assert len(load_split(lib, "test")) == 24
    script = "from rapt.cli.main import app; app()"
    run = [sys.executable, "-c", script, "diagnose"]
    out = subprocess.run([*run, "train", "--library", str(lib), "--out", str(tmp_path / "m"),
                          "--max-iter", "30"], capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "m" / "trees.skops").exists()
    out = subprocess.run([*run, "evaluate", "--library", str(lib), "--model", str(tmp_path / "m")],
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "### model: test" in out.stdout and "### rubric: test" in out.stdout
    assert "top-1" in out.stdout and "| swapped_channels |" in out.stdout


def test_shipped_model_loads_and_matches_todays_features(tiny, tmp_path):
    """The shipped model verifies, knows the simulator's 15 causes and expects exactly the
    features evidence_features computes; a tampered copy is refused."""
    import shutil

    from rapt.diagnose import DEFAULT_MODEL
    from rapt.diagnose.taxonomy import SIM_FAULT_TO_CAUSE

    model = DiagnosisModel.load(DEFAULT_MODEL)
    sim_causes = {v for k, v in SIM_FAULT_TO_CAUSE.items() if k not in ("bias", "freeze", "scale")}
    assert set(model.classes) == sim_causes
    assert model.feature_names == list(evidence_features(tiny[1][0][1]))
    assert diagnose(tiny[1][0][1])["classifier"] == "learned"
    copy = shutil.copytree(DEFAULT_MODEL, tmp_path / "copy")
    (copy / "model.json").write_text((copy / "model.json").read_text().replace("1", "2", 1))
    with pytest.raises(CheckpointError, match="SHA-256"):
        DiagnosisModel.load(copy)


def test_risk_profile_keys_are_the_features_keys():
    """The evidence's risk profile and the features agree on its fields."""
    from rapt.diagnose.features import RISK_KEYS
    from rapt.explain.evidence import risk_profile

    r = np.r_[np.zeros(60), np.linspace(0, 2, 40), np.full(60, 2.0)]
    prof = risk_profile(r, 80, 0.02)
    assert tuple(prof) == RISK_KEYS
    assert prof["before_max"] < 1.0 <= prof["after_1s_mean"] and prof["log_after_s"] == 1.6


def test_library_split_from_a_monitor_keeps_detections_and_evidence(dynamics_ckpt, tmp_path):
    """build_split on faulted episodes: only detections at or after the onset, each row with its
    fault and detection, and features recomputed from the stored evidence are the same."""
    from rapt.data.synthetic import generate_oscillators
    from rapt.diagnose.library import build_split, library_info, refeaturize

    src = tmp_path / "faults.npz"
    generate_oscillators(4, 10.0, "all", seed=4).save(src)
    s = build_split(tmp_path / "lib", "tiny", dynamics_ckpt, [src])
    counts = library_info(tmp_path / "lib")["tiny"]["counts"]
    assert counts["detected_after_onset"] == len(s) >= 1
    assert all(r["detection"] >= r["onset"] for r in s.rows)
    assert s.X.shape == (len(s), len(s.feature_names))
    again = refeaturize(tmp_path / "lib", "tiny")
    np.testing.assert_array_equal(np.isnan(again.X), np.isnan(s.X))
    np.testing.assert_allclose(np.nan_to_num(again.X), np.nan_to_num(s.X), rtol=1e-5)
