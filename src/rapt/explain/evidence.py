"""The evidence package of one detected episode: JSON plus figures.

``evidence.json`` holds what a diagnosis may use (detection, gates, saliency summary, kinematic
signatures, command history, task context) and, apart under ``ground_truth``, the recorded fault
label, which no diagnosis reads; it is there for evaluation only.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from rapt._atomic import atomic_path
from rapt.calibrate import Calibration
from rapt.checkpoint import Checkpoint
from rapt.data.episodes import Episodes
from rapt.errors import DataError, NotFittedError
from rapt.explain.groups import body_part, signal_kind
from rapt.explain.saliency import SaliencyConfig, integrated_gradients
from rapt.monitor.scorer import Scorer

SCHEMA = "rapt.evidence/1"
CONTEXT_META = ("task", "policy", "seconds", "fell", "fall_step", "start_frame", "randomized")


def detect(ckpt: Checkpoint, episodes: Episodes, index: int) -> dict[str, Any]:
    """Score one episode and describe its first alarm (``step`` None when it never alarms).

    Returns risk (T,), per-gate risks, the alarm step and the gates and dimensions that fired.
    """
    if ckpt.calibration is None:
        raise NotFittedError("checkpoint is not calibrated; run 'rapt calibrate' first")
    if not 0 <= index < len(episodes):
        raise DataError(f"episode index {index} outside 0..{len(episodes) - 1}")
    cal = Calibration.from_dict(ckpt.calibration)
    scores, obs, valid = Scorer(ckpt).score_episodes(episodes.select([index]))[0]
    valid = valid.copy()
    valid[: cal.config.warmup_steps] = False
    local, glob, rng = cal.risks(scores, obs)
    local = np.where(valid[:, None], local, -np.inf)
    glob = np.where(valid, glob, -np.inf)
    risk = cal.episode_risk(scores, obs, valid)
    alarms = np.nonzero(risk >= 1.0)[0]
    step = int(alarms[0]) if len(alarms) else None
    out: dict[str, Any] = {"step": step, "risk": risk, "local": local, "global": glob, "range": rng}
    if step is None:
        return out
    s = cal.risk_scale
    names = ckpt.dim_names
    fired = lambda r: [  # noqa: E731
        {"name": names[j], "risk": float(r[j] / s)} for j in np.argsort(-r) if r[j] / s >= 1.0
    ][:10]
    out["gates"] = {
        "local": fired(local[step]),
        "global": bool(glob[step] / s >= 1.0),
        "global_risk": float(glob[step] / s),
        "range": fired(rng[step]),
    }
    after = risk[step:]
    out["persistence"] = float((after >= 1.0).mean())
    return out


def signatures(obs: np.ndarray, names: list[str], dims: list[int], onset: int,
               detection: int) -> list[dict[str, Any]]:
    """Kinematic signatures of ``dims`` around the IG onset (physical units, ratios unitless).

    * ``frozen``: fraction of exactly repeated samples from detection - 25 to + 50 steps.
    * ``jump``: largest step change from the onset to the detection over the median step change before it.
    * ``amplitude_ratio``: std after / before the onset (restricted motion < 1, scaling != 1).
    * ``roughness_ratio``: std of the second difference after / before (noise > 1).
    * ``saturation``: fraction of samples after onset within 1 % of the episode's extreme.
    """
    T = len(obs)
    lo, hi = max(0, onset - 100), min(T, max(detection + 50, onset + 25))
    out = []
    for j in dims:
        x = obs[:, j].astype(np.float64)
        pre, post = x[lo:onset], x[onset:hi]
        if len(pre) < 5 or len(post) < 3:
            pre, post = x[: max(5, T // 4)], x[max(5, T // 4):]
        d_pre = np.abs(np.diff(pre))
        med = float(np.median(d_pre)) + 1e-9
        around = np.abs(np.diff(x[max(0, onset - 3): min(T, max(onset, detection) + 4)]))
        span = float(np.abs(x).max()) + 1e-9
        out.append({
            "name": names[j],
            "group": body_part(names[j]),
            "kind": signal_kind(names[j]),
            "frozen": _frozen(x[max(0, detection - 25): min(T, detection + 50)]),
            "jump": float(around.max() / med) if len(around) else 0.0,
            "amplitude_ratio": float((post.std() + 1e-9) / (pre.std() + 1e-9)),
            "roughness_ratio": float((np.diff(post, 2).std() + 1e-9) / (np.diff(pre, 2).std() + 1e-9))
            if len(post) > 3 and len(pre) > 3 else 1.0,
            "saturation": float((np.abs(post) >= 0.99 * span).mean()),
        })
    return out


def _frozen(x: np.ndarray) -> float:
    return float((np.abs(np.diff(x)) < 1e-9).mean()) if len(x) > 1 else 0.0


def _command_history(episodes: Episodes, index: int, detection: int) -> dict[str, Any] | None:
    names = episodes.dim_names
    cmd = [j for j, n in enumerate(names) if body_part(n) == "command"]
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


def build_evidence(
    ckpt: Checkpoint,
    episodes: Episodes,
    index: int,
    out_dir: str | os.PathLike | None = None,
    cfg: SaliencyConfig | None = None,
    keyframe: bool = True,
) -> dict[str, Any]:
    """Detect, explain and (with ``out_dir``) write ``evidence.json``, ``heatmap.png``,
    ``kinematics.png`` and, for simulator episodes where rendering works, ``keyframe.png``."""
    cfg = cfg or SaliencyConfig()
    det = detect(ckpt, episodes, index)
    ep = episodes[index]
    if det["step"] is None:
        raise DataError(f"episode {index} of {episodes.source} never alarms (peak risk "
                        f"{float(np.max(det['risk'])):.2f} < 1); nothing to explain")
    step = det["step"]
    # The range gate can fire on the very first sample (a bad initial state); forward dynamics
    # has no prediction there, so explain the first predicted step instead.
    ig_step = max(step, 1) if ckpt.model.objective == "forward_dynamics" else step
    sal = integrated_gradients(ckpt, ep.obs, ep.actions, ig_step, cfg, dt=episodes.dt)
    summary = sal.summary(cfg)
    onset = summary["onset_step"]
    d = len(ckpt.dim_names)
    obs_stats = [r for r in sal.dimension_stats(cfg) if r["name"] in ckpt.dim_names][:5]
    dims = [ckpt.dim_names.index(r["name"]) for r in obs_stats]
    obs_abs = float(np.abs(sal.attributions[:, :d]).sum())
    meta = ep.meta or {}
    evidence: dict[str, Any] = {
        "schema": SCHEMA,
        "episode": {"index": index, "source": episodes.source, "steps": ep.length,
                    "dt": episodes.dt, "n_dims": d},
        "detection": {
            "step": step,
            "time_s": step * episodes.dt,
            "time_from_start_s": step * episodes.dt,
            "peak_risk": float(np.max(det["risk"])),
            "persistence": det["persistence"],
            "gates": det["gates"],
        },
        "saliency": summary,
        "concentration": obs_stats[0]["abs_total"] / max(obs_abs, 1e-12) if obs_stats else 0.0,
        "signatures": signatures(ep.obs, ckpt.dim_names, dims, onset, step),
        "commands": _command_history(episodes, index, step),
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
            ep.obs, ckpt.dim_names, dims, step, episodes.dt, out / "kinematics.png",
            ig_onset=onset).name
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
