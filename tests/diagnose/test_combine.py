"""The rubric and the learned classifier combined (rapt.diagnose.combine), on the constructed walk.

A stub classifier with a fixed ranking stands for a model that has not seen the case; the
physical checks run on the walking log of conftest.py with one fault injected.
"""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

import rapt.diagnose as diag
from rapt.diagnose.combine import CombineConfig, combine, combined_rank
from rapt.diagnose.evaluate import evaluate_split, margin_sweep
from rapt.diagnose.features import feature_matrix
from rapt.diagnose.library import Split, save_split
from rapt.diagnose.offline import direct_check_scores, offline_scores
from rapt.errors import ConfigError
from rapt.explain.physical import physical_checks

CLASSES = ["sensor_noise", "motor_failure", "frozen_sensor", "sensor_bias", "imu_frame",
           "observation_latency", "swapped_channels"]  # fmt: skip


class StubModel:
    """A classifier that ranks every episode the same way (``order``, best first)."""

    def __init__(self, order: list[str]):
        self.classes = list(order)
        self.p = np.linspace(0.5, 0.01, len(order))
        self.p /= self.p.sum()

    def rank(self, features, top=3):
        return [(k, float(p), [f"stub reason for {k}"])
                for k, p in list(zip(self.classes, self.p, strict=True))[:top]]  # fmt: skip


def _evidence(walklog, obs, names, actions, anames, detection=None):
    det = detection or walklog.ONSET + 5
    return {
        "detection": {"step": det, "time_from_start_s": det * walklog.DT, "persistence": 1.0,
                      "peak_risk": 3.0, "gates": {"local": [], "range": [], "global": True}},
        "episode": {"steps": len(obs), "dt": walklog.DT, "n_dims": len(names)},
        "saliency": {"group_shares": {"legs": 0.4, "imu": 0.2, "actions": 0.3, "arms": 0.1}},
        "signatures": [],
        "concentration": 0.1,
        "checks": physical_checks(obs, walklog.schema(names), actions, anames, walklog.DT, det,
                                  det - 2),
        "ground_truth": {"fault": "none"},
    }  # fmt: skip


def _frozen(walklog, seed=0):
    obs, names, actions, anames = walklog.walk(seed)
    for n in ("q_left_knee", "dq_left_knee"):
        j = names.index(n)
        obs[walklog.ONSET :, j] = obs[walklog.ONSET - 1, j]
    return _evidence(walklog, obs, names, actions, anames)


def _noisy(walklog, seed=0):
    obs, names, actions, anames = walklog.walk(seed)
    rng = np.random.default_rng(seed + 7)
    for j, n in enumerate(names):
        if n.startswith(("q_", "dq_")):
            obs[walklog.ONSET :, j] += rng.normal(0, 0.05 if n.startswith("q_") else 1.0,
                                                  len(obs) - walklog.ONSET)  # fmt: skip
    return _evidence(walklog, obs, names, actions, anames)


def test_confident_frozen_check_is_not_overruled_by_a_classifier_ranking_something_else_first(
    walklog,
):
    """A stuck knee encoder: the classifier says sensor noise, the frozen check puts
    frozen_sensor first, the classifier's order follows, and the reasons say who decided."""
    ev = _frozen(walklog)
    ranked, d = combined_rank(ev, StubModel(CLASSES))
    assert [r["key"] for r in ranked] == ["frozen_sensor", "sensor_noise", "motor_failure"]
    assert d.decided_by == "physical check" and d.changed and d.classifier_top == "sensor_noise"
    assert "repeat exactly" in ranked[0]["reasoning"] and ranked[0]["decided_by"] == "physical check"
    assert ranked[1]["decided_by"] == "classifier" and "stub reason" in ranked[1]["reasoning"]
    assert "placed it #3" in d.reason and d.lead >= CombineConfig().margin


def test_diagnose_takes_the_combined_ranking_by_default_and_the_classifier_alone_on_request(
    walklog, monkeypatch
):
    """diagnose(): with a classifier the combination is the default path and says who decided;
    combine=None returns the classifier's ranking as it was."""
    stub = StubModel(CLASSES)
    monkeypatch.setattr(diag, "_load_model", lambda model: (stub, None))
    ev = _frozen(walklog)
    res = diag.diagnose(ev)
    assert res["classifier"] == "learned" and res["ranking"][0]["key"] == "frozen_sensor"
    assert res["combination"]["decided_by"] == "physical check"
    assert all("probability" in r for r in res["ranking"])
    alone = diag.diagnose(ev, combine=None)
    assert [r["key"] for r in alone["ranking"]] == CLASSES[:3] and "combination" not in alone


def test_unconfident_rubric_leaves_the_classifier_ranking_unchanged(walklog):
    """No direct check fires on a consistent walk, and a noise fault is no direct check: the
    classifier's ranking stands, whatever the rubric's own first cause."""
    obs, names, actions, anames = walklog.walk(0)
    for ev in (_evidence(walklog, obs, names, actions, anames), _noisy(walklog)):
        order = ["motor_failure", "imu_frame", "sensor_bias", "sensor_noise", "frozen_sensor"]
        ranked, d = combined_rank(ev, StubModel(order))
        assert [r["key"] for r in ranked] == order[:3]
        assert d.decided_by == "classifier" and not d.changed
        assert all(r["decided_by"] == "classifier" for r in ranked)
    assert offline_scores(ev)["sensor_noise"][0] > 0  # the rubric did see the noise


def test_a_check_below_the_margin_does_not_decide(walklog):
    """The same frozen check with a margin above its lead leaves the classifier's order and
    names the lead that fell short."""
    ev = _frozen(walklog)
    _, d0 = combined_rank(ev, StubModel(CLASSES))
    ranked, d = combined_rank(ev, StubModel(CLASSES), cfg=CombineConfig(margin=d0.lead + 0.5))
    assert [r["key"] for r in ranked] == CLASSES[:3]
    assert d.decided_by == "classifier" and "lead" in d.reason


def test_direct_check_scores_are_the_checks_share_of_the_rubric(walklog):
    """The direct checks never score more than the whole rubric, score nothing on a consistent
    walk, and give a frozen stream its full weight."""
    obs, names, actions, anames = walklog.walk(1)
    clean = _evidence(walklog, obs, names, actions, anames)
    assert all(s == 0 for s, _ in direct_check_scores(clean).values())
    ev = _frozen(walklog, 1)
    full, direct = offline_scores(ev), direct_check_scores(ev)
    assert all(direct[k][0] <= full[k][0] + 1e-9 for k in full)
    assert direct["frozen_sensor"][0] >= 6.0


def test_combine_keeps_only_known_causes_and_agrees_without_reordering():
    """When the classifier already ranks the checked cause first nothing moves; a rubric cause
    outside ``known`` is never inserted."""
    rubric = {"imu_frame": (7.0, ["jump"]), "external_push": (1.0, [])}
    direct = {"imu_frame": (5.0, ["the gravity direction turned at once"])}
    d = combine(["imu_frame", "external_push"], rubric, direct)
    assert d.keys == ["imu_frame", "external_push"] and "agree" in d.reason and not d.changed
    d = combine(["external_push", "sensor_noise"], rubric, direct, known=["external_push",
                                                                          "sensor_noise"])  # fmt: skip
    assert d.keys == ["external_push", "sensor_noise"] and d.decided_by == "classifier"


@pytest.mark.parametrize("kw", [{"margin": -1.0}, {"min_check": 0.0}])
def test_combine_config_refuses_impossible_thresholds(kw):
    with pytest.raises(ConfigError):
        CombineConfig(**kw)


@pytest.fixture(scope="module")
def library(walklog, tmp_path_factory):
    """A library split of frozen and noisy walks with its stored evidence, and a trained model
    that always puts sensor noise first."""
    lib = tmp_path_factory.mktemp("lib")
    pairs = [("frozen_sensor", _frozen(walklog, s)) for s in range(3)]
    pairs += [("sensor_noise", _noisy(walklog, s)) for s in range(3)]
    X, names = feature_matrix([e for _, e in pairs])
    rows = [{"label": c, "fault_params": {"severity": 0.5}} for c, _ in pairs]
    save_split(lib, "val", Split(X, names, [c for c, _ in pairs], rows))
    with gzip.open(lib / "val.evidence.jsonl.gz", "wt") as fh:
        for _, e in pairs:
            fh.write(json.dumps(e) + "\n")
    return lib, X, names


def test_evaluate_scores_the_combined_column_from_stored_evidence(library, monkeypatch):
    """evaluate_split: a classifier that always says sensor noise gets 3/6; combined, the frozen
    walks are found (6/6), every change of the first place is counted as right; a margin no lead
    reaches gives the classifier's numbers back."""
    from rapt.diagnose import classifier

    lib, X, names = library
    stub = StubModel(["sensor_noise", "motor_failure", "frozen_sensor"])
    stub.predict_proba = lambda Xa: np.tile(stub.p, (len(Xa), 1))
    stub.feature_names = names
    monkeypatch.setattr(classifier.DiagnosisModel, "load", staticmethod(lambda path: stub))
    res = evaluate_split(lib, "val", "any-model")
    assert res["model"]["top1"] == pytest.approx(0.5) and res["combined"]["top1"] == 1.0
    c = res["combination"]
    assert c["changed_top1"] == 3 and c["changed_and_right"] == 3
    assert c["changed_overruling_right"] == 0
    far = evaluate_split(lib, "val", "any-model", combine_cfg=CombineConfig(margin=1e6))
    assert far["combined"]["top1"] == far["model"]["top1"]
    rows = margin_sweep(lib, "val", "any-model", [0.0, 1e6], [4.0])
    assert [r["top1"] for r in rows if r["who"] == "combined"] == [1.0, 0.5]
