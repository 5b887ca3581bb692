"""Rule-based diagnosis from the evidence alone: no language model, no labelled failures.

A "physics of failure" rubric: each rule reads one observable property of the detection (which
body parts carry the attribution, how concentrated it is, onset time from episode start,
persistence, the gate that fired, kinematic signatures) and adds weight to the causes that would
produce it. Scores are relative; the output is a ranking with the reasons that produced it.
Causes missing from a user taxonomy are skipped (rules address causes by key).
"""

from __future__ import annotations

import math
from typing import Any

from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY, Cause
from rapt.explain.groups import side


def _pair(a: str, b: str) -> bool:
    """Same joint and kind on opposite sides (q_left_knee / q_right_knee)."""
    sa, sb = side(a), side(b)
    if not sa or not sb or sa == sb:
        return False
    return a.replace(sa, "") == b.replace(sb, "")


def offline_scores(evidence: dict[str, Any]) -> dict[str, tuple[float, list[str]]]:
    """Score per taxonomy key with the reasons, from one evidence package."""
    s: dict[str, float] = {c.key: 0.0 for c in DEFAULT_TAXONOMY}
    why: dict[str, list[str]] = {k: [] for k in s}

    def add(key: str, w: float, reason: str) -> None:
        if w > 0:
            s[key] += w
            why[key].append(f"{reason} (+{w:.2f})")

    sal, det = evidence["saliency"], evidence["detection"]
    shares = sal["group_shares"]
    sig = evidence["signatures"]
    top = sig[0] if sig else None
    conc = float(evidence.get("concentration", 0.0))
    persist = float(det.get("persistence", 0.0))
    t_start = float(det["time_from_start_s"])
    n_local = len(det["gates"]["local"])
    range_dims = [g["name"] for g in det["gates"]["range"]]
    fell = bool(evidence.get("context", {}).get("fell", False))
    broad = conc < 0.3

    sensors = ("sensor_noise", "sensor_bias", "frozen_sensor", "sensor_scaling", "swapped_channels")
    if conc > 0.3 and n_local <= 2:
        for k in sensors:
            add(k, 1.5 * conc, f"attribution concentrated on one reading ({conc:.0%})")
    if top is not None:
        add("frozen_sensor", 4.0 * top["frozen"], f"{top['name']} repeats exactly "
            f"({top['frozen']:.0%} of samples)")
        if top["frozen"] < 0.5:
            add("sensor_bias", min(top["jump"] / 4.0, 2.0) + (0.8 if conc > 0.4 else 0.0),
                f"{top['name']} jumps by {top['jump']:.1f}x its usual step")
            ratio = abs(math.log(max(top["amplitude_ratio"], 1e-6)))
            add("sensor_scaling", min(2.5 * ratio, 2.0),
                f"{top['name']} amplitude x{top['amplitude_ratio']:.2f} after the onset")
            add("sensor_noise", min(math.log(max(top["roughness_ratio"], 1.0)), 2.0) if
                top["roughness_ratio"] > 2.5 and top["jump"] < 4 else 0.0,
                f"{top['name']} roughness x{top['roughness_ratio']:.1f}")
        add("joint_limit_saturation", 2.5 * top["saturation"] if top["saturation"] > 0.3 else 0.0,
            f"{top['name']} pinned at its extreme")
        if top["kind"] == "gravity" and persist > 0.3:
            add("imu_frame", 2.0, "persistent gravity-direction error")
    if len(sig) >= 2 and _pair(sig[0]["name"], sig[1]["name"]):
        add("swapped_channels", 3.0, f"top pair {sig[0]['name']} / {sig[1]['name']} is left/right")
    if sum(x["frozen"] > 0.8 for x in sig) >= 3:
        add("communication_dropout", 2.5, "several readings frozen at once")

    imu = shares.get("imu", 0.0)
    if imu > 0.3:
        add("imu_frame", 1.0 * imu, f"IMU carries {imu:.0%} of the attribution")
        add("external_push", 2.0 * imu * (1.0 if persist < 0.3 else 0.4),
            "IMU-led" + (" transient" if persist < 0.3 else "") + " disturbance")
    legs = shares.get("legs", 0.0)
    if broad and legs > 0.3:
        add("terrain_contact", 1.5 * legs + (0.8 if fell else 0.0), f"legs broadly ({legs:.0%})")
        add("actuator_dynamics", 1.0 * legs * (1.0 if persist > 0.3 else 0.5), "legs, persistent")
        add("payload_mismatch", 0.8 * legs * (1.0 if persist > 0.5 else 0.4), "legs, persistent")
    if broad and shares.get("waist", 0.0) > 0.2:
        add("payload_mismatch", 1.0, "waist carries the attribution")
    acts = shares.get("actions", 0.0)
    actuated = any(x["kind"] in ("action", "other") and x["name"] != (top or {}).get("name")
                   for x in sig[:2])
    if acts > 0.25 or (top is not None and top["name"].startswith(("act_", "u"))):
        add("actuator_gain_loss", 2.0 * max(acts, 0.3), f"actions carry {acts:.0%}")
        add("motor_failure", 1.2 * max(acts, 0.3), "action-tracking mismatch")
        add("actuator_dynamics", 0.8 * max(acts, 0.3), "action-tracking mismatch")
    if actuated and persist > 0.1:
        add("actuator_gain_loss", 0.8, "effect persists after detection")
    if top is not None and top["amplitude_ratio"] > 2.0 and top["kind"] in ("position", "velocity"):
        add("motor_failure", 1.5, f"{top['name']} moves {top['amplitude_ratio']:.1f}x more")
    rough_many = sum(x["roughness_ratio"] > 2.0 for x in sig)
    if broad and rough_many >= 2:
        add("action_latency", 0.6 * rough_many, "oscillation across several dimensions")
        add("observation_latency", 0.5 * rough_many + 0.5 * imu, "oscillation, IMU involved")
    if t_start < 1.0:
        add("initialisation_error", 3.0, f"detected {t_start:.2f} s after the start")
    elif t_start < 2.5 and broad:
        add("controller_config", 1.0, "early, broad deviation")
    if shares.get("arms", 0.0) > 0.2 and legs > 0.2 and (top or {}).get("jump", 0) > 5:
        add("self_collision", 1.0, "arms and legs jump together")
    cmd = shares.get("command", 0.0)
    if cmd > 0.2 or any(n.startswith("cmd_") for n in range_dims):
        add("command_out_of_range", 3.0 if range_dims else 1.5 * cmd, "the command drives it")
    add("policy_out_of_distribution", 0.2, "no specific hardware signature (prior)")
    return {k: (s[k], why[k]) for k in s}


def offline_rank(evidence: dict[str, Any], taxonomy: list[Cause] | None = None,
                 top: int = 3) -> list[dict[str, Any]]:
    """The ``top`` causes, best first: ``{"id", "key", "name", "score", "reasoning"}``."""
    taxonomy = taxonomy or DEFAULT_TAXONOMY
    scores = offline_scores(evidence)
    ranked = sorted((c for c in taxonomy if c.key in scores),
                    key=lambda c: (-scores[c.key][0], c.id))
    if not ranked:
        raise ValueError("no cause of this taxonomy is known to the offline rules; use an LLM "
                         "provider or include default keys such as 'sensor_bias'")
    return [{"id": c.id, "key": c.key, "name": c.name, "score": round(scores[c.key][0], 3),
             "reasoning": "; ".join(scores[c.key][1]) or "no rule fired"} for c in ranked[:top]]
