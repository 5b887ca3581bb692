"""The rubric reads what the evidence recorded from the channel schema, never channel names."""

from __future__ import annotations

import copy

import numpy as np

from rapt.diagnose.features import evidence_features
from rapt.diagnose.offline import offline_scores


def _sig(name, group, body_part, side, kind, joint, **kw):
    base = {"frozen": 0.0, "jump": 1.2, "amplitude_ratio": 1.1, "roughness_ratio": 1.0,
            "saturation": 0.0}  # fmt: skip
    return {"name": name, "group": group, "body_part": body_part, "side": side, "kind": kind,
            "joint": joint, **base, **kw}  # fmt: skip


def _evidence(names=("q_left_knee", "q_right_knee", "cmd_vx", "left_knee", "right_knee")):
    """A G1-like detection: the knee readings lead, the command is out of range, both knees'
    drives track badly; ``names`` are the channel and joint names the log happens to use."""
    lk, rk, cmd, jl, jr = names
    return {
        "detection": {"step": 400, "time_from_start_s": 8.0, "persistence": 0.6, "peak_risk": 3.0,
                      "gates": {"local": [], "global": True, "accumulated": False,
                                "range": [{"name": cmd, "risk": 2.0, "group": "command",
                                           "body_part": "command", "side": None,
                                           "kind": "command", "joint": None}]}},
        "episode": {"steps": 700, "dt": 0.02, "n_dims": 96},
        "saliency": {"group_shares": {"legs": 0.45, "torso": 0.25, "actions": 0.2, "imu": 0.1},
                     "onset_before_detection_s": 0.3},
        "signatures": [_sig(lk, "legs", "left_leg", "left", "position", jl),
                       _sig(rk, "legs", "right_leg", "right", "position", jr)],
        "concentration": 0.2,
        "checks": {"tracking": {"joints": [
            {"name": jl, "ratio": 12.0, "offset": 3.0, "offset_rad": 0.02, "r2": 0.9,
             "lag_change": 0, "body_part": "left_leg"},
            {"name": jr, "ratio": 10.0, "offset": 3.0, "offset_rad": 0.02, "r2": 0.9,
             "lag_change": 0, "body_part": "right_leg"}]}},
    }  # fmt: skip


def _reasons(scores, key):
    return " ".join(scores[key][1])


def test_other_names_with_the_same_declarations_score_the_same():
    """Channels called c17 / c42 / sp0 with the G1's declared fields (roles, body parts, joints)
    give the same scores: the left/right pair, the command out of range and the leg drives are
    all found."""
    g1 = offline_scores(_evidence())
    other = offline_scores(_evidence(("c17", "c42", "sp0", "left_knee", "right_knee")))
    assert {k: v[0] for k, v in g1.items()} == {k: v[0] for k, v in other.items()}
    assert "left/right" in _reasons(other, "swapped_channels")
    assert "the command drives it" in _reasons(other, "command_out_of_range")
    assert "2 leg joints" in _reasons(other, "actuator_gain_loss")
    assert "torso" in _reasons(other, "payload_mismatch")


def test_undeclared_channels_named_like_the_g1_get_no_name_based_rule():
    """Evidence from a log without a schema (kind other, body part unknown) gets none of the
    declaration-based rules, although its names read q_left_knee / cmd_vx."""
    ev = _evidence()
    for s in ev["signatures"]:
        s.update(group="unknown", body_part="unknown", side=None, kind="other", joint=None)
    ev["detection"]["gates"]["range"][0].update(group="unknown", body_part="unknown", kind="other")
    for j in ev["checks"]["tracking"]["joints"]:
        j["body_part"] = "unknown"
    ev["saliency"]["group_shares"] = {"unknown": 0.8, "actions": 0.2}
    s = offline_scores(ev)
    assert "left/right" not in _reasons(s, "swapped_channels")
    assert "leg joints" not in _reasons(s, "actuator_gain_loss")
    assert s["command_out_of_range"][0] == 0.0  # an undeclared channel is not called a command


def test_evidence_written_with_the_waist_group_gives_the_same_features():
    """Packages written before the torso had its body-part name (``waist``) give the learned
    model the same feature vector."""
    new = _evidence()
    old = copy.deepcopy(new)
    shares = old["saliency"]["group_shares"]
    shares["waist"] = shares.pop("torso")
    f_old, f_new = evidence_features(old), evidence_features(new)
    assert list(f_old) == list(f_new)
    np.testing.assert_equal(list(f_old.values()), list(f_new.values()))
