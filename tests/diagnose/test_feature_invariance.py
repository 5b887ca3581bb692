"""Evidence features that do not belong to one monitor.

The same fault seen through two monitors that differ only in scale (one k times as sensitive
relative to its own nominal tails, or with another global scale on its gates) must give the same
monitor-relative features, where the raw risk magnitudes differ; evidence written before the
calibration scale was stored still featurises, and the shipped model still ranks from it.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from rapt.data.synthetic import generate_oscillators
from rapt.diagnose import DEFAULT_MODEL, diagnose
from rapt.diagnose.classifier import DiagnosisModel, TrainConfig, fit
from rapt.diagnose.features import (
    MONITOR_SCALED,
    READS,
    FeatureRow,
    evidence_features,
    feature_matrix,
)
from rapt.explain.evidence import build_evidence, detect
from rapt.explain.saliency import SaliencyConfig

CFG = SaliencyConfig(n_steps=8)
RISK_REL = ("m_risk_before_mean_rel", "m_risk_before_max_rel", "m_risk_after_1s_mean_rel",
            "m_risk_after_3s_mean_rel", "m_risk_after_3s_max_rel", "m_gate_local_top_share",
            "m_gate_global_over_local_log")  # fmt: skip


@pytest.fixture(scope="module")
def bias():
    return generate_oscillators(1, 10.0, "bias", seed=7)


@pytest.fixture(scope="module")
def base(dynamics_ckpt, bias):
    det = detect(dynamics_ckpt, bias, 0)
    return det, build_evidence(dynamics_ckpt, bias, 0, cfg=CFG, keyframe=False, detection=det)


def _more_sensitive(det: dict, k: float) -> dict:
    """The detection of a monitor that sees this fault k times as far beyond its nominal tails
    (every gate risk times k) and alarms at the same step."""
    out = copy.deepcopy(det)
    for key in ("risk", "local", "global"):
        out[key] = np.asarray(det[key]) * k
    g = out["gates"]
    g["local"] = [{**r, "risk": r["risk"] * k} for r in g["local"]]
    g["global_risk"] = g["global_risk"] * k
    return out


def test_monitor_k_times_as_sensitive_gives_the_same_relative_risk_features(
    dynamics_ckpt, bias, base
):
    """Through a monitor 4x as sensitive the raw risk magnitudes move by about log 4 (or 4x),
    the monitor-relative risk profile and gate features stay the same."""
    det, ev_a = base
    k = 4.0
    ev_b = build_evidence(dynamics_ckpt, bias, 0, cfg=CFG, keyframe=False,
                          detection=_more_sensitive(det, k))  # fmt: skip
    fa, fb = evidence_features(ev_a, "all"), evidence_features(ev_b, "all")
    assert fb["det_peak_risk_log"] - fa["det_peak_risk_log"] == pytest.approx(math.log(k), rel=1e-6)
    assert fb["gate_local_max_log"] - fa["gate_local_max_log"] == pytest.approx(math.log(k), rel=1e-6)
    assert fb["risk_after_1s_mean"] == pytest.approx(k * fa["risk_after_1s_mean"], rel=1e-6)
    for name in RISK_REL:
        assert math.isfinite(fa[name]), name
        assert fb[name] == pytest.approx(fa[name], rel=1e-6, abs=1e-9), name
    # the v2 set keeps none of the raw magnitudes that moved
    v2 = evidence_features(ev_b, "v2")
    assert not set(MONITOR_SCALED) & set(v2) and set(RISK_REL) <= set(v2)


def test_monitor_with_another_global_scale_gives_the_same_tail_unit_features(
    dynamics_ckpt, bias, base
):
    """A monitor whose per-hour operating point put twice the global scale on its gates: the
    fired risks halve, the score in units of the channel's own tail and nominal quantiles, read
    through each monitor's stored calibration scale, does not move."""
    det_a, ev_a = base
    cal = dynamics_ckpt.require_calibration()
    other = dynamics_ckpt.with_calibration(dataclasses.replace(cal, risk_scale=2 * cal.risk_scale))
    det_b = detect(other, bias, 0)
    assert det_b["step"] == det_a["step"]  # a large bias: the same alarm step
    ev_b = build_evidence(other, bias, 0, cfg=CFG, keyframe=False, detection=det_b)
    assert ev_b["monitor_scale"]["risk_scale"] == pytest.approx(2 * ev_a["monitor_scale"]["risk_scale"])
    fa, fb = evidence_features(ev_a, "all"), evidence_features(ev_b, "all")
    assert fa["gate_local_max_log"] - fb["gate_local_max_log"] == pytest.approx(math.log(2), rel=1e-6)
    for name in ("m_gate_local_tail_log", "m_gate_local_z_log", "m_global_z_log"):
        assert math.isfinite(fa[name]), name
        assert fb[name] == pytest.approx(fa[name], abs=1e-6), name


def test_evidence_without_calibration_scale_still_featurises(base):
    """Evidence written before ``monitor_scale`` existed gives the same v1 features, NaN for the
    features that need the calibration scale, and the relative risk features all the same."""
    _, ev = base
    old = {k: v for k, v in ev.items() if k != "monitor_scale"}
    new_v1, old_v1 = evidence_features(ev), evidence_features(old)
    assert list(new_v1) == list(old_v1)
    np.testing.assert_array_equal(np.array(list(new_v1.values())), np.array(list(old_v1.values())))
    oa = evidence_features(old, "all")
    assert math.isnan(oa["m_gate_local_tail_log"]) and math.isnan(oa["m_gate_local_z_log"])
    assert math.isfinite(oa["m_risk_after_1s_mean_rel"])
    X, names = feature_matrix([old, ev], "v2")
    assert X.shape == (2, len(names)) and "risk_after_1s_mean" not in names


def test_shipped_model_still_ranks_old_and_new_evidence_alike(base):
    """The shipped model (v1 features) reads its features by name: evidence with and without the
    calibration scale gets the same ranking and probabilities."""
    _, ev = base
    model = DiagnosisModel.load(DEFAULT_MODEL)
    old = {k: v for k, v in ev.items() if k != "monitor_scale"}
    a, b = model.rank(evidence_features(ev)), model.rank(evidence_features(old))
    assert [k for k, _, _ in a] == [k for k, _, _ in b]
    np.testing.assert_allclose([p for _, p, _ in a], [p for _, p, _ in b], rtol=1e-6)
    assert diagnose(old)["classifier"] == "learned"


def test_model_trained_on_v2_ranks_from_default_features(base):
    """A model trained on the v2 set finds its monitor-relative features in the default row's
    ``extra``, so ``diagnose`` with it sees real values, not NaN."""
    _, ev = base
    rng = np.random.default_rng(0)
    names = list(evidence_features(ev, "v2"))
    X = rng.normal(size=(40, len(names))).astype(np.float32)
    y = ["sensor_bias" if x > 0 else "sensor_noise" for x in X[:, names.index("m_risk_after_1s_mean_rel")]]
    model = fit(X, y, names, cfg=TrainConfig(max_iter=5, min_samples_leaf=2))
    row = evidence_features(ev)  # v1, as diagnose computes it
    assert isinstance(row, FeatureRow) and "m_risk_after_1s_mean_rel" not in row
    x = model.features_of(row)
    assert np.isfinite(x[names.index("m_risk_after_1s_mean_rel")])
    assert diagnose(ev, model=None)["ranking"]  # the rubric path is unaffected too


def test_calibration_scale_is_a_declared_read_and_labels_stay_unread(base):
    """``monitor_scale`` is among the sections features read; poisoning the labels and the
    simulator context changes no feature of any set."""
    _, ev = base
    assert "monitor_scale" in READS
    poisoned = copy.deepcopy(ev)
    poisoned["ground_truth"] = {"fault": "frozen_sensor", "onset": 0, "label": 1}
    poisoned["context"] = {"task": "dance", "fell": True, "fall_step": 3}
    a, b = evidence_features(ev, "all"), evidence_features(poisoned, "all")
    np.testing.assert_array_equal(np.array(list(a.values())), np.array(list(b.values())))


def test_cli_builds_a_split_in_a_feature_set_and_refeaturizes_it(dynamics_dir, tmp_path):
    """`rapt diagnose library --feature-set v2` writes v2 columns; `rapt diagnose refeaturize`
    recomputes the same split as v1 from its stored evidence, and an unknown set names the
    choices."""
    from typer.testing import CliRunner

    from rapt.cli.main import app
    from rapt.data.synthetic import generate_oscillators
    from rapt.diagnose.library import load_evidence, load_split

    src = tmp_path / "eps.npz"
    generate_oscillators(6, 10.0, "all", seed=4).save(src)
    lib = tmp_path / "lib"
    run = CliRunner().invoke
    res = run(app, ["diagnose", "library", str(src), "-c", str(dynamics_dir), "-l", str(lib),
                    "--split", "t-1", "--feature-set", "v2"])  # fmt: skip
    assert res.exit_code == 0, res.output
    v2 = load_split(lib, "t-1")
    assert len(v2) > 0 and "m_gate_local_tail_log" in v2.feature_names
    assert "risk_after_1s_mean" not in v2.feature_names
    res = run(app, ["diagnose", "refeaturize", "-l", str(lib), "--split", "t-*", "--feature-set", "v1"])
    assert res.exit_code == 0, res.output
    v1 = load_split(lib, "t-1")
    assert v1.feature_names == list(evidence_features(load_evidence(lib, "t-1")[0], "v1"))
    assert "m_gate_local_tail_log" not in v1.feature_names and v1.labels == v2.labels
    bad = run(app, ["diagnose", "refeaturize", "-l", str(lib), "--split", "t-1", "--feature-set", "v9"])
    assert bad.exit_code != 0 and "v1, monitor, v2, all" in bad.output
