"""Rule-based diagnosis from the evidence alone: no language model, no labelled failures.

A "physics of failure" rubric: each rule reads one observable property of the detection and adds
weight to the causes that would produce it. Two layers:

* the saliency rubric (weight ``SALIENCY_WEIGHT``): which body parts carry the attribution, how
  concentrated it is, persistence, the gate that fired, signatures of the top dimensions;
* the physical checks (``evidence["checks"]``, see ``rapt.explain.physical.physical_checks``):
  frozen or replayed readings, positions that do not integrate their velocities, a gyro that
  disagrees with the turning gravity direction, joints that stop following their targets, and
  the alarm time from the start of the log.

Scores are relative; the output is a ranking with the reasons that produced it. Causes missing
from a user taxonomy are skipped (rules address causes by key). What a channel is (its group,
body part, side, kind, joint) is what the evidence recorded from the channel schema
(:func:`rapt.explain.groups.describe`); no rule reads it from a channel's name. Only the feet and
knee rules pick joints by their declared joint names (``ankle``, ``foot``, ``knee``). Thresholds
were set by hand on a development set of simulated walks (docs/explain.md), never fitted to labels.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from rapt.channels import region_of
from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY, Cause

Add = Callable[[str, float, str], None]
"""``add(cause_key, weight, reason)``: what every rule calls."""


def _cut_short(evidence: dict[str, Any], seconds: float) -> bool:
    """The log ends within ``seconds`` of the alarm: the run was cut off (a fall or a stop).
    Read from the log's own length, not from any simulator flag."""
    ep, det = evidence.get("episode", {}), evidence["detection"]
    steps = ep.get("steps")
    return steps is not None and (steps - det["step"]) * ep.get("dt", 0.02) < seconds


def _pair(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Two signatures of the same kind of the mirrored joint on opposite sides (q_left_knee /
    q_right_knee), as the schema declares them: opposite ``side``, the same ``kind`` and joints
    whose declared names differ only by the side."""
    sa, sb, ja, jb = a.get("side"), b.get("side"), a.get("joint"), b.get("joint")
    if not sa or not sb or sa == sb or not ja or not jb or a.get("kind") != b.get("kind"):
        return False
    return ja.replace(sa, "") == jb.replace(sb, "")


def _share(shares: dict[str, float], group: str) -> float:
    """The attribution share of ``group``; evidence written before the torso had its body-part
    name calls it ``waist``."""
    if group == "torso":
        return float(shares.get("torso", shares.get("waist", 0.0)))
    return float(shares.get(group, 0.0))


def _saliency_rules(evidence: dict[str, Any], add: Add) -> None:
    """The saliency rubric: attribution shares and concentration, the gates and the signatures
    of the most attributed dimensions (it reads no physical check)."""
    sig = evidence["signatures"]
    # commands are held constant between changes by design: their "frozen" says nothing
    top = next((x for x in sig if x["kind"] != "command"), None)
    conc = float(evidence.get("concentration", 0.0))
    det = evidence["detection"]
    if conc > 0.3 and len(det["gates"]["local"]) <= 2:
        for k in (
            "sensor_noise",
            "sensor_bias",
            "frozen_sensor",
            "sensor_scaling",
            "swapped_channels",
        ):
            add(k, 1.5 * conc, f"attribution concentrated on one reading ({conc:.0%})")
    if top is not None:
        _top_signature_rules(top, float(det.get("persistence", 0.0)), conc, add)
    # only readings can be swapped; left/right actions move together in any gait
    if len(sig) >= 2 and _pair(sig[0], sig[1]) and sig[0]["kind"] != "action":
        add("swapped_channels", 3.0, f"top pair {sig[0]['name']} / {sig[1]['name']} is left/right")
    if sum(x["frozen"] > 0.8 for x in sig) >= 3:
        add("communication_dropout", 2.5, "several readings frozen at once")
    _share_rules(evidence, top, add)
    _context_rules(evidence, top, add)


def _top_signature_rules(top: dict[str, Any], persist: float, conc: float, add: Add) -> None:
    """What the most attributed reading did around the onset."""
    add(
        "frozen_sensor",
        4.0 * top["frozen"],
        f"{top['name']} repeats exactly ({top['frozen']:.0%} of samples)",
    )
    if top["frozen"] < 0.5:
        add(
            "sensor_bias",
            min(top["jump"] / 4.0, 2.0) + (0.8 if conc > 0.4 else 0.0),
            f"{top['name']} jumps by {top['jump']:.1f}x its usual step",
        )
        ratio = abs(math.log(max(top["amplitude_ratio"], 1e-6)))
        add(
            "sensor_scaling",
            min(2.5 * ratio, 2.0),
            f"{top['name']} amplitude x{top['amplitude_ratio']:.2f} after the onset",
        )
        add(
            "sensor_noise",
            min(math.log(max(top["roughness_ratio"], 1.0)), 2.0)
            if top["roughness_ratio"] > 2.5 and top["jump"] < 4
            else 0.0,
            f"{top['name']} roughness x{top['roughness_ratio']:.1f}",
        )
    add(
        "joint_limit_saturation",
        2.5 * top["saturation"] if top["saturation"] > 0.3 else 0.0,
        f"{top['name']} pinned at its extreme",
    )
    if top["kind"] == "gravity" and persist > 0.3:
        add("imu_frame", 2.0, "persistent gravity-direction error")
    if top["amplitude_ratio"] > 2.0 and top["kind"] in ("position", "velocity"):
        add("motor_failure", 1.5, f"{top['name']} moves {top['amplitude_ratio']:.1f}x more")


def _share_rules(evidence: dict[str, Any], top: dict[str, Any] | None, add: Add) -> None:
    """Which body parts carry the attribution, and for how long."""
    shares, sig = evidence["saliency"]["group_shares"], evidence["signatures"]
    persist = float(evidence["detection"].get("persistence", 0.0))
    broad = float(evidence.get("concentration", 0.0)) < 0.3
    fell = _cut_short(evidence, 2.0)
    imu = _share(shares, "imu")
    if imu > 0.3:
        add("imu_frame", 1.0 * imu, f"IMU carries {imu:.0%} of the attribution")
        add(
            "external_push",
            2.0 * imu * (1.0 if persist < 0.3 else 0.4),
            "IMU-led" + (" transient" if persist < 0.3 else "") + " disturbance",
        )
    legs = _share(shares, "legs")
    if broad and legs > 0.3:
        add("terrain_contact", 1.5 * legs + (0.8 if fell else 0.0), f"legs broadly ({legs:.0%})")
        add("actuator_dynamics", 1.0 * legs * (1.0 if persist > 0.3 else 0.5), "legs, persistent")
        add("payload_mismatch", 0.8 * legs * (1.0 if persist > 0.5 else 0.4), "legs, persistent")
    if broad and _share(shares, "torso") > 0.2:
        add("payload_mismatch", 1.0, "the torso (waist joints) carries the attribution")
    acts = _share(shares, "actions")
    actuated = any(
        x["kind"] in ("action", "other") and x["name"] != (top or {}).get("name") for x in sig[:2]
    )
    if acts > 0.25 or (top is not None and top["kind"] == "action"):
        add("actuator_gain_loss", 2.0 * max(acts, 0.3), f"actions carry {acts:.0%}")
        add("motor_failure", 1.2 * max(acts, 0.3), "action-tracking mismatch")
        add("actuator_dynamics", 0.8 * max(acts, 0.3), "action-tracking mismatch")
    if actuated and persist > 0.1:
        add("actuator_gain_loss", 0.8, "effect persists after detection")
    rough_many = sum(x["roughness_ratio"] > 2.0 for x in sig)
    if broad and rough_many >= 2:
        add("action_latency", 0.6 * rough_many, "oscillation across several dimensions")
        add("observation_latency", 0.5 * rough_many + 0.5 * imu, "oscillation, IMU involved")


def _context_rules(evidence: dict[str, Any], top: dict[str, Any] | None, add: Add) -> None:
    """Timing, the command and the prior."""
    shares, det = evidence["saliency"]["group_shares"], evidence["detection"]
    t_start = float(det["time_from_start_s"])
    if 1.0 <= t_start < 2.5 and float(evidence.get("concentration", 0.0)) < 0.3:
        add("controller_config", 1.0, "early, broad deviation")
    arms, legs = _share(shares, "arms"), _share(shares, "legs")
    if arms > 0.2 and legs > 0.2 and (top or {}).get("jump", 0) > 5:
        add("self_collision", 1.0, "arms and legs jump together")
    range_dims = det["gates"]["range"]
    cmd = _share(shares, "command")
    if cmd > 0.2 or any(g.get("kind") == "command" for g in range_dims):
        add("command_out_of_range", 3.0 if range_dims else 1.5 * cmd, "the command drives it")
    add("policy_out_of_distribution", 0.2, "no specific hardware signature (prior)")


# --- Rules over the physical consistency checks (evidence["checks"]) ------------------------------
# Each rule names the physics that links a cause to what it reads. Strong, specific signatures
# (a frozen or replayed stream, a broken kinematic identity) weigh 4-7; weaker or shared ones 1-3.


def _stream_rules(ck: dict[str, Any], add: Add) -> None:
    """Frozen and replayed readings: things a live, noisy sensor never does."""
    frozen = ck.get("frozen") or []
    if frozen:
        names = ", ".join(f["name"] for f in frozen[:4])
        add(
            "frozen_sensor",
            6.0,
            f"{len(frozen)} reading(s) repeat exactly for >= "
            f"{min(f['steps'] for f in frozen)} steps ({names}): a live sensor always has noise",
        )
        if len(frozen) >= 12:
            add("communication_dropout", 3.0, "many readings frozen at once: the stream stopped")
    rep = ck.get("replayed") or {}
    if rep.get("steps", 0) >= 1:
        add(
            "observation_latency",
            6.0,
            f"the whole sensor vector repeats the one {rep['lag']} "
            f"steps earlier ({rep['steps']} steps): a stale buffer, readings arrive late",
        )
        add("communication_dropout", 2.0, "old sensor messages re-sent")


def _moving(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r.get("slope_ratio") is not None]


def _off(ratio: float, tol: float = 1.3) -> bool:
    return not 1.0 / tol <= ratio <= tol


def _position_velocity_rules(pv: dict[str, Any], add: Add, shaken: bool) -> None:
    """A position is the integral of its velocity; faults of one reading break that identity.
    ``shaken``: the body was jolted at the onset, when one-step mismatches are impacts."""
    rows = pv["coordinates"]
    noisy = pv["noise_ratio"] >= 1.8
    if noisy:
        add(
            "sensor_noise",
            min(2.0 * math.log2(pv["noise_ratio"]), 5.0),
            f"position/velocity mismatch {pv['noise_ratio']:.1f}x noisier on the median "
            "coordinate: every reading got noisier, the motion did not",
        )
    moving = _moving(rows)
    off = [r for r in moving if _off(r["slope_ratio"])]
    feet = [r for r in off if "ankle" in r["name"] or "foot" in r["name"]]
    body = [r for r in off if r not in feet]  # away from the feet's impacts
    if moving and len(off) >= max(3, 0.6 * len(moving)):
        med = float(np.median([r["slope_ratio"] for r in off]))
        add(
            "sensor_scaling",
            4.0,
            f"{len(off)}/{len(moving)} coordinates move x{med:.2f} of what "
            "their velocities integrate to: the velocity readings are scaled",
        )
    elif off and len(feet) == len(off) and len(feet) >= 2:
        add(
            "terrain_contact",
            3.0,
            "only the ankles' positions and velocities disagree "
            "(stick-slip chatter faster than the sampling): the feet slip",
        )
        add("actuator_dynamics", 1.0, "ankle stick-slip can also be joint friction")
    elif body and not noisy and len(body) <= 4:
        names = ", ".join(f"{r['name']} x{r['slope_ratio']:.2f}" for r in body[:4])
        add(
            "sensor_scaling",
            4.0,
            f"positions of {names} move a different amount than their "
            "velocities integrate to: those position readings are scaled",
        )
    if not noisy:
        _jump_rules(pv, add, shaken)


def _jump_rules(pv: dict[str, Any], add: Add, shaken: bool) -> None:
    """Positions that jump or drift with no matching velocity (away from the feet's impacts and
    not while the body is jolted)."""
    rows = {r["name"]: r for r in pv["coordinates"]}
    swap = pv.get("swap")
    pair = set(swap["pair"]) if swap else set()
    if swap and swap["size"] >= 3.0 and min(rows[n]["isolation"] for n in pair) >= 2.0:
        add(
            "swapped_channels",
            5.0,
            f"{swap['pair'][0]} and {swap['pair'][1]} jump by equal and "
            f"opposite amounts at step {swap['step']}: the two readings were exchanged",
        )
    body = [r for n, r in rows.items() if "ankle" not in n and n not in pair]
    jumps = [] if shaken else [r for r in body if r["jump"] >= 3.0 and r["isolation"] >= 3.0]
    steps = [r["jump_step"] for r in jumps]
    together = max((sum(abs(t - u) <= 1 for u in steps) for t in steps), default=0)
    if together >= max(4, len(body) // 2):
        add(
            "observation_latency",
            3.0,
            f"{together} joint positions jump at the same step with "
            "no velocity behind them: the whole reading skipped in time (a delay setting in)",
        )
        add("communication_dropout", 1.5, "readings skipped")
    elif jumps:
        add(
            "sensor_bias",
            2.0,
            f"{jumps[0]['name']} jumps once by {jumps[0]['jump']:.1f}x the "
            "largest usual mismatch with no velocity behind it: an offset appeared",
        )
        add("sensor_scaling", 1.0, "a scale change also makes a position jump")
    drifting = (
        []
        if shaken
        else [r for r in body if r["drift"] >= 4.0 and not _off(r["slope_ratio"] or 1.0)]
    )
    if drifting:
        names = ", ".join(r["name"] for r in drifting[:3])
        add(
            "sensor_bias",
            2.0 + 1.0 * (len(drifting) >= 2),
            f"{names} drift away from their integrated velocity: a reading creeping off",
        )


def _imu_rules(imu: dict[str, Any], pv_noise: float, add: Add) -> None:
    """Gravity seen from the pelvis must turn with the gyro (dg/dt = g x w)."""
    gain, offset, noise = imu.get("gyro_gain"), imu.get("gyro_offset"), imu.get("noise_ratio")
    kept = (imu.get("gyro_corr") or 0.0) >= 0.75  # a scale keeps the correlation, noise does not
    jolted = imu["gyro_peak"] >= 4.0  # violent motion: the gravity-implied rate is unreliable
    if gain is not None and pv_noise < 1.5 and _off(gain, 1.35) and kept and not jolted:
        add(
            "sensor_scaling",
            4.0,
            f"the gyro reports x{gain:.2f} the rate the turning gravity "
            "direction implies: the gyro is scaled",
        )
    if gain is not None and not kept and gain < 0.6:
        add("sensor_noise", 1.0, "the gravity direction jitters more than the gyro explains")
    if offset is not None and offset >= 0.15:
        add(
            "sensor_bias",
            4.0,
            f"the gyro is off by {offset:.2f} rad/s from the rate gravity "
            "implies: a gyro bias or drift",
        )
        add("imu_frame", 1.0, "an IMU fault")
    calm = noise is not None and noise <= 1.6 and (offset or 0.0) < 0.15
    if imu["jump"] >= 2.5 and imu["isolation"] >= 2.0 and calm:
        add(
            "imu_frame",
            5.0,
            f"the gravity direction turned at once ({imu['jump']:.1f}x the "
            "largest usual step) with no rotation on the gyro, and both agree again after: "
            "the IMU frame changed",
        )
    elif calm and imu["tilt_shift_deg"] >= 2.0 and imu["gyro_peak"] < 2.0:
        add(
            "payload_mismatch",
            1.0,
            f"posture leans {imu['tilt_shift_deg']:.1f} deg without a shove",
        )
        add("imu_frame", 0.8, "gravity direction shifted")


def _tracking_rules(
    tr: dict[str, Any], pv_noise: float, add: Add, coords: dict[str, dict[str, Any]], falling: bool
) -> None:
    """A PD drive makes its joint follow the action target with a fixed lag. ``falling``: the
    run ends within a second of the alarm (a fall), when limbs flail whatever the cause."""
    _lag_rules(tr.get("lag_change"), add)
    if pv_noise < 1.5:  # with noisy readings every joint seems to track worse
        _drive_rules(tr["joints"], coords, falling, add)
        _load_rules(tr["joints"], add)
    mir = tr.get("mirrored")
    if mir and mir["size_rad"] >= 0.3 and mir["ratio"] >= 10:
        add(
            "swapped_channels",
            2.5,
            f"{mir['pair'][0]} and {mir['pair'][1]} sit "
            f"{mir['size_rad']:.2f} rad off their targets in opposite directions",
        )
    _transient_rules(tr, add)


def _lag_rules(lag: float | None, add: Add) -> None:
    """Every joint answers its target later than at the start: the loop got slower."""
    if lag is None or lag < 2.0:
        return
    w = 3.0 if lag >= 2.5 else 1.5
    add(
        "action_latency",
        w,
        f"joints follow their targets {lag:.1f} steps later than before: the loop got slower",
    )
    add("observation_latency", 0.8 * w, "slower loop (late readings look the same)")
    add("actuator_dynamics", 0.4 * w, "a torque lag also delays the joints")


def _drive_rules(
    joints: list[dict[str, Any]], coords: dict[str, dict[str, Any]], falling: bool, add: Add
) -> None:
    """Joints that stop following their targets while their own sensors stay consistent: the
    joint really moves that way, so the drive, not the sensor, is at fault."""
    if len(joints) < 2:
        return
    first, second = joints[0], joints[1]
    c = coords.get(first["name"], {})
    consistent = c.get("jump", 0.0) < 2.0 and c.get("drift", 0.0) < 3.0
    alone = first["ratio"] >= 15 and first["ratio"] >= 1.7 * second["ratio"]
    if alone and consistent and not falling:
        add(
            "motor_failure",
            5.0,
            f"{first['name']} alone stopped following its target (error "
            f"x{first['ratio']:.0f}, offset {first['offset_rad']:+.2f} rad) while its position "
            "and velocity agree: the joint really moves, unpowered",
        )
        add("actuator_gain_loss", 2.0, "one drive lost its grip")
    legs = [j for j in joints if j["ratio"] >= 8 and region_of(j.get("body_part")) == "legs"]
    if len(legs) >= 2:
        add(
            "actuator_gain_loss",
            1.5,
            f"{len(legs)} leg joints track their targets "
            f"{legs[0]['ratio']:.0f}x worse with consistent sensors",
        )
        add("motor_failure", 1.0, "leg drives not following")


def _load_rules(joints: list[dict[str, Any]], add: Add) -> None:
    """The knees carry the body: with more mass a PD drive holds it only with a larger error, so
    both knees settle further bent than their targets (knee angles grow with flexion)."""
    knees = [j["offset_rad"] for j in joints if "knee" in j["name"]]
    if len(knees) == 2 and min(knees) >= 0.04 and float(np.mean(knees)) >= 0.07:
        add(
            "payload_mismatch",
            4.0,
            f"both knees sit {np.mean(knees):.2f} rad further bent "
            "than their targets: the drives hold a heavier body",
        )


def _transient_rules(tr: dict[str, Any], add: Add) -> None:
    """Tracking that goes bad at the onset and recovers: something hit the robot and left."""
    early, late = tr.get("early"), tr.get("late")
    if early is not None and late is not None and early >= 2.5 and late <= 0.5 * early:
        add(
            "external_push",
            2.5,
            f"tracking error x{early:.1f} in the first second, back to "
            f"x{late:.1f} later: a disturbance that passed",
        )


def _shove_rules(ck: dict[str, Any], evidence: dict[str, Any], add: Add) -> None:
    """A shove: the body's rotation rate spikes at the onset."""
    imu = ck.get("imu") or {}
    peak = imu.get("gyro_peak")
    if peak is not None and peak >= 3.0:
        add("external_push", 2.0, f"angular rate {peak:.1f}x the largest before, at the onset")
    if _cut_short(evidence, 1.0):
        add(
            "external_push",
            1.5,
            "the run ends within 1 s of the alarm: a sudden, large disturbance",
        )
        add("terrain_contact", 1.0, "sudden end (a fall)")


def _timing_rules(evidence: dict[str, Any], add: Add) -> None:
    """An alarm within the first second: the episode started outside the trained states."""
    t_start = float(evidence["detection"]["time_from_start_s"])
    if t_start < 1.0:
        add(
            "initialisation_error",
            5.0,
            f"detected {t_start:.2f} s after the start, before any fault could have built up",
        )


def _check_rules(evidence: dict[str, Any], add: Add) -> None:
    """The rules over ``evidence["checks"]`` (absent in packages from before they existed)."""
    ck = evidence.get("checks") or {}
    if not ck:
        return
    _stream_rules(ck, add)
    pv = ck.get("position_velocity")
    pv_noise = pv["noise_ratio"] if pv else 1.0
    coords = {r["name"]: r for r in pv["coordinates"]} if pv else {}
    imu = ck.get("imu") or {}
    falling = _cut_short(evidence, 1.0)
    shaken = (imu.get("gyro_peak") or 0.0) >= 3.0 or falling
    if pv:
        _position_velocity_rules(pv, add, shaken)
    if ck.get("imu"):
        _imu_rules(ck["imu"], pv_noise, add)
    if ck.get("tracking"):
        _tracking_rules(ck["tracking"], pv_noise, add, coords, falling)
    _shove_rules(ck, evidence, add)


SALIENCY_WEIGHT = 0.5
"""Weight of the saliency rubric next to the physical checks: attribution says where the model
was surprised, the checks say which physical relation broke, so they lead where they apply."""


def _scorer() -> tuple[dict[str, float], dict[str, list[str]], Add]:
    """Zeroed scores and reasons per default key, and the ``add`` that fills them."""
    s: dict[str, float] = {c.key: 0.0 for c in DEFAULT_TAXONOMY}
    why: dict[str, list[str]] = {k: [] for k in s}

    def add(key: str, w: float, reason: str) -> None:
        if w > 0:
            s[key] += w
            why[key].append(f"{reason} (+{w:.2f})")

    return s, why, add


def direct_check_scores(evidence: dict[str, Any]) -> dict[str, tuple[float, list[str]]]:
    """The part of :func:`offline_scores` that comes from direct physical checks alone, per key:
    readings that repeat exactly or replay an earlier vector (``frozen``, ``replayed``), the gyro
    against the turning gravity direction (IMU frame jump, gyro gain, gyro offset: ``imu``) and the
    change of the joints' lag behind their targets (``tracking.lag_change``). These read one
    physical relation each and no saliency, so a firing one is evidence a learned model cannot
    outweigh by pattern (:mod:`rapt.diagnose.combine`). Same weights and reasons as in the rubric."""
    s, why, add = _scorer()
    ck = evidence.get("checks") or {}
    if ck:
        _stream_rules(ck, add)
        pv = ck.get("position_velocity")
        if ck.get("imu"):
            _imu_rules(ck["imu"], pv["noise_ratio"] if pv else 1.0, add)
        if ck.get("tracking"):
            _lag_rules(ck["tracking"].get("lag_change"), add)
    return {k: (s[k], why[k]) for k in s}


def offline_scores(evidence: dict[str, Any]) -> dict[str, tuple[float, list[str]]]:
    """Score per taxonomy key with the reasons, from one evidence package."""
    s, why, add = _scorer()

    def add_saliency(key: str, w: float, reason: str) -> None:
        add(key, SALIENCY_WEIGHT * w, reason)

    _saliency_rules(evidence, add_saliency)
    _timing_rules(evidence, add)
    _check_rules(evidence, add)
    return {k: (s[k], why[k]) for k in s}


def offline_rank(
    evidence: dict[str, Any], taxonomy: list[Cause] | None = None, top: int = 3
) -> list[dict[str, Any]]:
    """The ``top`` causes, best first: ``{"id", "key", "name", "score", "reasoning"}``."""
    taxonomy = taxonomy or DEFAULT_TAXONOMY
    scores = offline_scores(evidence)
    ranked = sorted(
        (c for c in taxonomy if c.key in scores), key=lambda c: (-scores[c.key][0], c.id)
    )
    if not ranked:
        raise ValueError(
            "no cause of this taxonomy is known to the offline rules; use an LLM "
            "provider or include default keys such as 'sensor_bias'"
        )
    return [
        {
            "id": c.id,
            "key": c.key,
            "name": c.name,
            "score": round(scores[c.key][0], 3),
            "reasoning": "; ".join(scores[c.key][1]) or "no rule fired",
        }
        for c in ranked[:top]
    ]
