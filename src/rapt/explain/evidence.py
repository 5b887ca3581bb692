"""The evidence package of one detected episode: JSON plus figures.

``evidence.json`` holds what a diagnosis may use (detection, gates, saliency summary, kinematic
signatures, physical consistency checks, the monitor's calibration scale, command history, task
context) and, apart under
``ground_truth``, the recorded fault label, which no diagnosis reads; it is there for evaluation
only.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from rapt._atomic import atomic_path
from rapt.channels import ChannelSchema
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.errors import DataError
from rapt.explain.groups import describe
from rapt.explain.physical import physical_checks
from rapt.explain.saliency import SaliencyConfig, integrated_gradients
from rapt.monitor.scorer import Scorer

SCHEMA = "rapt.evidence/1"
CONTEXT_META = ("task", "policy", "seconds", "fell", "fall_step", "start_frame", "randomized")


def detect(ckpt: Checkpoint, episodes: Episodes, index: int) -> dict[str, Any]:
    """Score one episode and describe its first alarm (``step`` None when it never alarms).

    The alarm step comes from the calibration's own decision rule
    (:meth:`rapt.calibrate.Calibration.episode_risk`), so it is the step the streaming monitor
    alarms at. The single-step gate risks (1.0 at each gate's boundary) only describe which gates
    and dimensions were over their boundary there; ``accumulated`` is True when none was, i.e. the
    alarm came from evidence accumulated over steps (persistence, CUSUM).

    Returns risk (T,), per-gate risks, the alarm step and the gates and dimensions that fired.
    """
    cal = ckpt.require_calibration()
    if not 0 <= index < len(episodes):
        raise DataError(f"episode index {index} outside 0..{len(episodes) - 1}")
    scores, obs, valid = Scorer(ckpt).score_episodes(episodes.select([index]))[0]
    risk = cal.episode_risk(scores, obs, valid)
    alarms = np.nonzero(risk >= 1.0)[0]
    step = int(alarms[0]) if len(alarms) else None
    local, glob, rng = cal.risks(scores, obs)
    scored = np.asarray(valid, bool).copy()
    scored[: cal.config.warmup_steps] = False
    local = np.where(scored[:, None], local, -np.inf)
    glob = np.where(scored, glob, -np.inf)
    out: dict[str, Any] = {"step": step, "risk": risk, "local": local, "global": glob, "range": rng}
    if step is None:
        return out
    names = ckpt.dim_names

    def fired(r: np.ndarray) -> list[dict[str, Any]]:
        return [{"name": names[j], "risk": float(r[j])} for j in np.argsort(-r) if r[j] >= 1.0][:10]

    gates = {
        "local": fired(local[step]),
        "global": bool(glob[step] >= 1.0),
        "global_risk": float(glob[step]),
        "range": fired(rng[step]),
    }
    gates["accumulated"] = not (gates["local"] or gates["global"] or gates["range"])
    out["gates"] = gates
    after = risk[step:]
    out["persistence"] = float((after >= 1.0).mean())
    return out


def signatures(
    obs: np.ndarray, schema: ChannelSchema, dims: list[int], onset: int, detection: int
) -> list[dict[str, Any]]:
    """Kinematic signatures of ``dims`` around the IG onset (physical units, ratios unitless).

    Each names its channel and what the schema declares it to be (attribution ``group``,
    ``body_part``, ``side``, signal ``kind``, ``joint``; :func:`rapt.explain.groups.describe`).

    * ``frozen``: fraction of exactly repeated samples from detection - 25 to + 50 steps.
    * ``jump``: largest step change from the onset to the detection over the median step change before it.
    * ``amplitude_ratio``: std after / before the onset (restricted motion < 1, scaling != 1).
    * ``roughness_ratio``: std of the second difference after / before (noise > 1).
    * ``saturation``: fraction of samples after onset within 1 % of the episode's extreme.
    """
    T = len(obs)
    names = schema.names
    lo, hi = max(0, onset - 100), min(T, max(detection + 50, onset + 25))
    out = []
    for j in dims:
        x = obs[:, j].astype(np.float64)
        pre, post = x[lo:onset], x[onset:hi]
        if len(pre) < 5 or len(post) < 3:
            pre, post = x[: max(5, T // 4)], x[max(5, T // 4) :]
        d_pre = np.abs(np.diff(pre))
        med = float(np.median(d_pre)) + 1e-9
        around = np.abs(np.diff(x[max(0, onset - 3) : min(T, max(onset, detection) + 4)]))
        span = float(np.abs(x).max()) + 1e-9
        out.append(
            {
                "name": names[j],
                **describe(schema.channels[j]),
                "frozen": _frozen(x[max(0, detection - 25) : min(T, detection + 50)]),
                "jump": float(around.max() / med) if len(around) else 0.0,
                "amplitude_ratio": float((post.std() + 1e-9) / (pre.std() + 1e-9)),
                "roughness_ratio": float(
                    (np.diff(post, 2).std() + 1e-9) / (np.diff(pre, 2).std() + 1e-9)
                )
                if len(post) > 3 and len(pre) > 3
                else 1.0,
                "saturation": float((np.abs(post) >= 0.99 * span).mean()),
            }
        )
    return out


def _frozen(x: np.ndarray) -> float:
    return float((np.abs(np.diff(x)) < 1e-9).mean()) if len(x) > 1 else 0.0


def _command_history(
    episodes: Episodes, schema: ChannelSchema, index: int, detection: int
) -> dict[str, Any] | None:
    """The declared command channels (role ``command``) every 0.5 s and at the detection."""
    names = episodes.dim_names
    cmd = schema.indices("command").tolist()
    if not cmd:
        return None
    obs = episodes.obs[index]
    stride = max(1, int(round(0.5 / episodes.dt)))
    return {
        "names": [names[j] for j in cmd],
        "every_s": stride * episodes.dt,
        "values": obs[::stride, cmd].round(3).tolist(),
        "at_detection": obs[detection, cmd].round(3).tolist(),
    }


def _declared_gates(gates: dict[str, Any], schema: ChannelSchema) -> dict[str, Any]:
    """The fired gates with what the schema declares each fired channel to be."""

    def with_spec(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [{**r, **describe(schema[r["name"]])} for r in rows]

    return {**gates, "local": with_spec(gates["local"]), "range": with_spec(gates["range"])}


def role_shares(attributions: np.ndarray, schema: ChannelSchema, smooth: int = 5) -> dict[str, Any]:
    """Share of the absolute attribution per declared role and per declared body group, and each
    role's onset (steps before the window end where its smoothed |attribution| first passes 20 %
    of its peak). Columns past the schema's (the action inputs of forward dynamics) count as
    ``action_input``."""
    mag = np.abs(attributions)
    d = len(schema)
    total = max(float(mag.sum()), 1e-300)
    roles = [c.role for c in schema.channels] + ["action_input"] * (mag.shape[1] - d)
    groups = [c.body_part for c in schema.channels] + ["action_input"] * (mag.shape[1] - d)
    by_role: dict[str, float] = {}
    by_group: dict[str, float] = {}
    onset: dict[str, int] = {}
    col = mag.sum(axis=0)
    for j, (r, g) in enumerate(zip(roles, groups, strict=True)):
        by_role[r] = by_role.get(r, 0.0) + float(col[j]) / total
        by_group[g] = by_group.get(g, 0.0) + float(col[j]) / total
    kernel = np.ones(max(smooth, 1)) / max(smooth, 1)
    for r in set(roles):
        x = np.convolve(mag[:, [j for j, rr in enumerate(roles) if rr == r]].sum(1), kernel, "same")
        if x.max() > 0:
            onset[r] = int(len(x) - np.nonzero(x >= 0.2 * x.max())[0][0])
    return {"roles": by_role, "groups": by_group, "onset_steps_before_end": onset}


def risk_profile(risk: np.ndarray, step: int, dt: float) -> dict[str, float]:
    """The decision risk (1.0 = alarm) around the alarm: before it (the build-up), after it (how
    the deviation evolves) and how long the log runs after it (a run cut short ends early)."""
    n1, n3 = int(round(1.0 / dt)), int(round(3.0 / dt))
    r = np.where(np.isfinite(risk), risk, 0.0)
    before = r[max(0, step - n1) : step]
    after1, after3 = r[step : step + n1], r[step : step + n3]
    rise = np.nonzero(r[:step] >= 0.5)[0]
    return {
        "before_mean": float(before.mean()) if len(before) else 0.0,
        "before_max": float(before.max()) if len(before) else 0.0,
        "rise_s": float((step - rise[0]) * dt) if len(rise) else 0.0,
        "after_1s_mean": float(after1.mean()),
        "after_3s_mean": float(after3.mean()),
        "after_3s_max": float(after3.max()),
        "after_3s_alarm": float((after3 >= 1.0).mean()),
        "peak_after_s": float(int(np.argmax(r[step:])) * dt),
        "log_after_s": float((len(r) - step) * dt),
    }


def calibration_scale(cal: Any) -> dict[str, Any]:
    """What the monitor's own calibration knows about its nominal scores, for expressing
    score-derived evidence relative to this monitor (``evidence["monitor_scale"]``).

    Per dimension (in the monitor's order, ``names``): the local gate's base and tail threshold
    and the nominal score quantiles ``score_q50`` / ``score_qhi``; the same for the mean score
    (``global_*``); and ``risk_scale``, the global scale the per-hour operating point put on the
    single-step gates (risk 1.0 = a score ``base + risk_scale * (thr - base)``). Quantiles the
    calibration did not record are None."""
    rep = cal.report

    def opt(key: str) -> Any:
        v = rep.get(key) if hasattr(rep, "get") else None
        return None if v is None else np.asarray(v, np.float64).tolist()

    return {
        "names": list(cal.dim_names),
        "risk_scale": float(cal.risk_scale),
        "local_base": np.asarray(cal.local_base, np.float64).tolist(),
        "local_thr": np.asarray(cal.local_thr, np.float64).tolist(),
        "score_q50": opt("score_q50"),
        "score_qhi": opt("score_qhi"),
        "global_base": float(cal.global_base),
        "global_thr": float(cal.global_thr),
        "global_q50": opt("mean_q50"),
        "global_qhi": opt("mean_qhi"),
    }


def build_evidence(
    ckpt: Checkpoint,
    episodes: Episodes,
    index: int,
    out_dir: str | os.PathLike | None = None,
    cfg: SaliencyConfig | None = None,
    keyframe: bool = True,
    channels: ChannelSchema | None = None,
    detection: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Detect, explain and (with ``out_dir``) write ``evidence.json``, ``heatmap.png``,
    ``kinematics.png`` and, for simulator episodes where rendering works, ``keyframe.png``.

    ``channels``: what each channel is (roles for the physical checks); default the episodes'
    declared schema, else the checkpoint's. Checks whose roles are missing are listed in
    ``checks["roles"]["not_run"]``, never silently skipped. ``detection``: the result of
    :func:`detect` for this episode when the caller already has it."""
    cfg = cfg or SaliencyConfig()
    schema = channels if channels is not None else episodes.channels
    schema = schema if schema is not None else ckpt.channel_schema()
    schema.check_names(episodes.dim_names, where="episodes")
    det = detection if detection is not None else detect(ckpt, episodes, index)
    ep = episodes[index]
    if det["step"] is None:
        raise DataError(
            f"episode {index} of {episodes.source} never alarms (peak risk "
            f"{float(np.max(det['risk'])):.2f} < 1); nothing to explain"
        )
    step = det["step"]
    # The range gate can fire on the very first sample (a bad initial state); forward dynamics
    # has no prediction there, so explain the first predicted step instead.
    ig_step = max(step, 1) if ckpt.model.objective == "forward_dynamics" else step
    sal = integrated_gradients(ckpt, ep.obs, ep.actions, ig_step, cfg, dt=episodes.dt,
                               channels=schema)
    summary = sal.summary(cfg)
    onset = summary["onset_step"]
    d = len(ckpt.dim_names)
    obs_stats = [r for r in sal.dimension_stats(cfg) if r["name"] in ckpt.dim_names][:5]
    dims = [ckpt.dim_names.index(r["name"]) for r in obs_stats]
    obs_abs = float(np.abs(sal.attributions[:, :d]).sum())
    meta = ep.meta or {}
    evidence: dict[str, Any] = {
        "schema": SCHEMA,
        "episode": {
            "index": index,
            "source": episodes.source,
            "steps": ep.length,
            "dt": episodes.dt,
            "n_dims": d,
        },
        "detection": {
            "step": step,
            "time_s": step * episodes.dt,
            "time_from_start_s": step * episodes.dt,
            "peak_risk": float(np.max(det["risk"])),
            "persistence": det["persistence"],
            "gates": _declared_gates(det["gates"], schema),
        },
        "saliency": summary,
        "saliency_roles": role_shares(sal.attributions, schema, cfg.smooth),
        "risk_profile": risk_profile(det["risk"], step, episodes.dt),
        "concentration": obs_stats[0]["abs_total"] / max(obs_abs, 1e-12) if obs_stats else 0.0,
        "signatures": signatures(ep.obs, schema, dims, onset, step),
        "checks": physical_checks(
            ep.obs, schema, ep.actions, episodes.action_names, episodes.dt, step, onset
        ),
        "monitor_scale": calibration_scale(ckpt.require_calibration()),
        "commands": _command_history(episodes, schema, index, step),
        "context": {k: meta[k] for k in CONTEXT_META if k in meta},
        "figures": {},
        "ground_truth": {"fault": ep.fault, "onset": int(ep.onset), "label": int(ep.label)},
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        from rapt.explain.figures import heatmap, kinematics

        evidence["figures"]["heatmap"] = heatmap(sal, out / "heatmap.png", cfg).name
        evidence["figures"]["kinematics"] = kinematics(
            ep.obs, ckpt.dim_names, dims, step, episodes.dt, out / "kinematics.png", ig_onset=onset
        ).name
        if keyframe:
            from rapt.explain.keyframe import render_keyframe

            png, note = render_keyframe(ep, episodes.dim_names, step, out / "keyframe.png")
            if png is not None:
                evidence["figures"]["keyframe"] = png.name
            evidence["figures"]["keyframe_note"] = note
        np.save(out / "attributions.npy", sal.attributions)
        evidence["config"] = asdict(cfg)
        with atomic_path(out / "evidence.json") as tmp:
            tmp.write_text(json.dumps(evidence, indent=2))
    return evidence


def load_evidence(path: str | os.PathLike) -> dict[str, Any]:
    """Read ``evidence.json`` (or a directory holding it)."""
    p = Path(path)
    p = p / "evidence.json" if p.is_dir() else p
    if not p.exists():
        raise DataError(f"{p}: no evidence file; run 'rapt explain' first")
    ev = json.loads(p.read_text())
    if ev.get("schema") != SCHEMA:
        raise DataError(f"{p}: schema {ev.get('schema')!r}, expected {SCHEMA!r}")
    return ev
