"""The offline rule-based classifier on detected synthetic faults."""

from __future__ import annotations

from rapt.data.synthetic import generate_oscillators
from rapt.diagnose import DEFAULT_TAXONOMY, diagnose, offline_rank
from rapt.explain import build_evidence, detect

SENSOR = {c.key for c in DEFAULT_TAXONOMY if c.family == "sensor"}


def _detected(ckpt, eps):
    for i in range(len(eps)):
        step = detect(ckpt, eps, i)["step"]
        if step is not None and step >= eps.onsets[i]:
            yield build_evidence(ckpt, eps, i)


def test_bias_ranks_a_sensor_cause_top3(dynamics_ckpt):
    """For detected bias episodes a sensor-type cause is in the top 3 (sensor_bias top-1 mostly)."""
    evs = list(_detected(dynamics_ckpt, generate_oscillators(6, 10.0, "bias", seed=7)))
    assert len(evs) >= 4
    top3 = [any(r["key"] in SENSOR for r in offline_rank(ev)) for ev in evs]
    top1 = [offline_rank(ev)[0]["key"] == "sensor_bias" for ev in evs]
    assert all(top3) and sum(top1) >= 0.6 * len(evs)


def test_gain_loss_ranks_actuator_cause(dynamics_ckpt):
    """Detected actuator gain loss puts actuator_gain_loss in the top 3."""
    evs = list(_detected(dynamics_ckpt, generate_oscillators(8, 10.0, "gain", seed=4)))
    assert evs
    hits = [any(r["key"] == "actuator_gain_loss" for r in offline_rank(ev)) for ev in evs]
    assert sum(hits) >= 0.6 * len(evs)


def test_offline_is_default_and_explains_itself(dynamics_ckpt):
    """With no provider the diagnosis is offline, three causes, each with its reasons; without
    a learned model the rubric ranks."""
    ev = next(_detected(dynamics_ckpt, generate_oscillators(2, 10.0, "bias", seed=7)))
    assert diagnose(ev)["classifier"] == "learned"
    res = diagnose(ev, model=None)
    assert res["provider"] == "offline" and res["classifier"] == "rubric" and len(res["ranking"]) == 3
    assert "jumps" in res["ranking"][0]["reasoning"] or "concentrated" in res["ranking"][0]["reasoning"]


def test_early_detection_points_at_initialisation():
    """A detection 0.3 s after the start ranks initialisation error first."""
    ev = {"detection": {"time_from_start_s": 0.3, "persistence": 0.5,
                        "gates": {"local": [], "range": [], "global": True}},
          "saliency": {"group_shares": {"legs": 0.5, "imu": 0.2, "waist": 0.3}},
          "signatures": [], "concentration": 0.1, "context": {}}
    assert offline_rank(ev)[0]["key"] == "initialisation_error"
