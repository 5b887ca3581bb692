"""Physical consistency checks of one log: does what the sensors report obey physics?

Each check compares the readings with a relation physics imposes (a position is the integral of
its velocity; gravity seen from the pelvis turns with the gyro; a PD-driven joint follows its
target) or with the robot's own log before the onset (the reference window). They read the
observation and action streams and the detection only: no label, no simulator truth.

Channels are found by their declared role (:class:`rapt.channels.ChannelSchema`: ``joint_pos``,
``joint_vel``, ``gyro``, ``gravity`` / ``orientation``, ``command``, ``last_action``), never by
name. A check whose roles are missing does not run; :func:`physical_checks` lists it under
``not_run`` with the roles it needs, so a diagnosis can say its confidence is reduced.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rapt.channels import ChannelSchema

NON_SENSOR_ROLES = ("command", "last_action")
"""Roles that are not sensor readings: held commands and the policy's own outputs."""

CHECK_ROLES: dict[str, tuple[str, ...]] = {
    "position_velocity": ("joint_pos", "joint_vel"),
    "imu": ("gyro", "gravity"),
    "tracking": ("joint_pos", "last_action"),
}
"""The roles each role-specific check needs (``imu`` also accepts ``orientation`` for gravity)."""


# --- Windows ---------------------------------------------------------------------------------------


def _steps(seconds: float, dt: float) -> int:
    return int(round(seconds / dt))


def check_windows(T: int, detection: int, onset: int, dt: float):
    """``(a, ref, post, search)``: ``a`` = the earlier of IG onset and detection; ``ref`` = the
    log from 0.5 s up to 0.2 s before ``a`` (at most 6 s; None if under 1.5 s); ``post`` = from
    ``a`` on (at most 8 s, without the log's last 0.3 s, where a fall or a stop shows; None if
    under 10 steps);
    ``search`` = from the end of ``ref`` to the end of ``post``, where an onset event may lie."""
    a = max(0, min(onset, detection))
    lo = _steps(0.5, dt)
    hi = min(a - _steps(0.2, dt), lo + _steps(6.0, dt))
    ref = (lo, hi) if hi - lo >= _steps(1.5, dt) else None
    end = T - _steps(0.3, dt)
    post = (a, min(end, a + _steps(8.0, dt)))
    post = post if post[1] - post[0] >= 10 else None
    search = (ref[1], post[1]) if ref and post else None
    return a, ref, post, search


def _longest_repeat(x: np.ndarray, start: int) -> int:
    """Longest run of exactly repeated samples that reaches step ``start`` or later."""
    same = np.r_[False, np.diff(x) == 0]
    best = run = 0
    for t, s in enumerate(same):
        run = run + 1 if s else 0
        if t >= start:
            best = max(best, run)
    return best


def frozen_channels(
    obs: np.ndarray, names: list[str], sensors: list[int], start: int, min_steps: int = 10
) -> list[dict[str, Any]]:
    """Sensor channels (columns ``sensors``) repeating one value exactly for ``min_steps`` or
    more steps at or after ``start``: measurement noise makes that impossible for a live sensor."""
    out = []
    for j in sensors:
        run = _longest_repeat(obs[:, j], start)
        if run >= min_steps:
            out.append({"name": names[j], "steps": run})
    return sorted(out, key=lambda r: -r["steps"])


def replayed_readings(
    obs: np.ndarray, sensors: list[int], start: int, max_lag: int = 10
) -> dict[str, int]:
    """Steps after ``start`` whose whole sensor vector (>= 90 % of the live channels) equals the
    one ``lag`` <= ``max_lag`` steps earlier: a stale buffer re-sending old readings, which is how
    observation latency sets in (a stalled state-estimation thread)."""
    live = [j for j in sensors if np.any(np.diff(obs[start:, j]) != 0)]
    if len(live) < 4:
        return {"steps": 0, "lag": 0}
    x = obs[:, live]
    lags = []
    for t in range(max(start, max_lag), len(x)):
        same = [k for k in range(1, max_lag + 1) if (x[t] == x[t - k]).mean() >= 0.9]
        if same:
            lags.append(same[0])
    return {"steps": len(lags), "lag": int(np.median(lags)) if lags else 0}


def _mirror(joint: str) -> str | None:
    """The other side's joint (left_knee -> right_knee), None without a side."""
    for a, b in (("left", "right"), ("right", "left")):
        if a in joint:
            return joint.replace(a, b)
    return None


def _isolation(x: np.ndarray, guard: int = 5) -> float:
    """Largest value over the largest one more than ``guard`` steps away from it: high for a
    single step event, about 1 when large values recur (violent motion, noise)."""
    if len(x) < 2 * guard + 2:
        return 1.0
    k = int(x.argmax())
    rest = np.r_[x[: max(0, k - guard)], x[k + guard + 1 :]]
    return float(x[k] / (rest.max() + 1e-12)) if len(rest) else 1.0


def _integral(v: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative trapezoid integral along axis 0, same length as ``v`` (starts at 0)."""
    steps = (v[1:] + v[:-1]) / 2 * dt
    return np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum(steps, 0)])


def _k_step(x: np.ndarray, seg: tuple[int, int], k: int) -> np.ndarray:
    return x[seg[0] + k : seg[1]] - x[seg[0] : seg[1] - k]


def _coordinate(p, ip, dt, ref, post, search, k) -> dict[str, Any]:
    r1 = np.diff(p) - np.diff(ip)  # one-step displacement the velocity does not explain
    s_ref, s_post = r1[ref[0] : ref[1] - 1], r1[post[0] : post[1] - 1]
    noise, top = float(s_ref.std()) + 1e-9, float(np.abs(s_ref).max()) + 1e-9
    seg = np.abs(r1[search[0] : search[1] - 1])
    row = {
        "noise_ratio": float(s_post.std()) / noise,
        "jump": float(seg.max() / top) if len(seg) else 0.0,
        "jump_step": int(search[0] + seg.argmax()) + 1 if len(seg) else None,
        "isolation": _isolation(seg),
        "drift": float(abs(s_post.mean()) / noise * np.sqrt(len(s_post))),
        "slope_ratio": None,
    }
    slopes = []
    for w in (ref, post):
        dp, di = _k_step(p, w, k), _k_step(ip, w, k)
        slopes.append(float(np.dot(dp, di) / np.dot(di, di)) if di.std() > 4 * noise else None)
    if None not in slopes and slopes[0] > 0:
        row["slope_ratio"] = slopes[1] / slopes[0]
    return row, r1, top


def position_velocity(obs, pairs, dt, ref, post, search, k: int = 5) -> dict[str, Any] | None:
    """A position must be the integral of its velocity. Per coordinate (``q_J`` with ``dq_J``):

    * ``slope_ratio``: k-step displacement over integrated velocity, after / before (scaling one
      of the two readings by s gives s or 1/s);
    * ``noise_ratio``: std of the one-step residual, after / before (added noise raises it);
    * ``jump``: largest one-step residual after the reference over the reference's largest (a
      position that jumps with no velocity: an offset appearing), at ``jump_step``;
    * ``drift``: |mean residual| after the onset as a t-statistic (a drift the velocity lacks).

    ``swap``: a left/right pair whose positions jump at the same step by opposite amounts (two
    readings exchanged). ``pairs``: (joint, position column, velocity column)."""
    if not pairs or ref is None or post is None or post[1] - post[0] < 3 * k:
        return None
    rows, resid = [], {}
    for coord, jp, jv in pairs:
        ip = _integral(obs[:, jv].astype(np.float64), dt)
        row, r1, top = _coordinate(obs[:, jp].astype(np.float64), ip, dt, ref, post, search, k)
        rows.append({"name": coord, **row})
        resid[coord] = (r1 / top)[search[0] : search[1] - 1]
    swap = None
    for coord, r in resid.items():
        other = _mirror(coord)
        if other not in resid or not coord.startswith("left"):
            continue
        o = resid[other]
        opposite = (r * o < 0) & (np.abs(r + o) < 0.3 * (np.abs(r) + np.abs(o)))
        size = np.where(opposite, np.minimum(np.abs(r), np.abs(o)), 0.0)
        if size.max(initial=0.0) > (swap or {}).get("size", 0.0):
            swap = {
                "pair": [coord, other],
                "size": float(size.max()),
                "step": int(search[0] + size.argmax()) + 1,
            }
    return {
        "coordinates": rows,
        "noise_ratio": float(np.median([r["noise_ratio"] for r in rows])),
        "swap": swap,
    }


def _gyro_from_gravity(g: np.ndarray, dt: float) -> np.ndarray:
    """Body angular rate perpendicular to gravity implied by the turning gravity direction:
    dg/dt = g x w  =>  w_perp = -(g x dg/dt) / |g|^2 (central differences, ends repeated)."""
    dg = np.gradient(g, dt, axis=0)
    return -np.cross(g, dg) / np.maximum((g**2).sum(1, keepdims=True), 1e-9)


def _gyro_fit(w_g: np.ndarray, w_perp: np.ndarray, seg, limit: float = np.inf):
    """Reported ~ gain * implied + offset (per axis) on ``seg``, over the steps whose implied
    rate is at most ``limit`` (rad/s): (gain, offset (3,), residual std, correlation)."""
    lo, hi = seg
    x, y = w_g[lo:hi], w_perp[lo:hi]
    keep = np.linalg.norm(x, axis=1) <= limit
    x, y = x[keep], y[keep]
    if len(x) < 20 or x.std() < 1e-4:
        return None
    X = np.zeros((3 * len(x), 4))
    X[:, 0] = x.ravel()
    for c in range(3):
        X[c::3, 1 + c] = 1.0
    coef, *_ = np.linalg.lstsq(X, y.ravel(), rcond=None)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = float(np.corrcoef(x.ravel(), y.ravel())[0, 1])
    return float(coef[0]), coef[1:], float((y.ravel() - X @ coef).std()), corr


def imu_consistency(g, w, dt, ref, post, search) -> dict[str, Any] | None:
    """Gravity seen from the pelvis turns with the body: dg/dt = g x w. From the reported gyro
    and gravity direction:

    * ``gyro_gain``: reported over gravity-implied angular rate, after / before (a gyro scaling
      error s gives s); ``gyro_offset``: change of the constant difference (rad/s, a gyro bias);
      ``noise_ratio``: residual std after / before; ``gyro_corr``: their correlation after /
      before (a scale or an offset keeps it, noise lowers it);
    * ``jump``: largest one-step gravity change the gyro does not explain, after the reference,
      over the reference's largest (the frame turned at once);
    * ``tilt_shift_deg``: mean gravity direction after vs before the onset;
    * ``gyro_peak``: largest angular rate from 0.5 s before to 1 s after the onset over the
      reference's largest (a shove).

    ``g``: (T, 3) gravity direction in the body frame; ``w``: (T, 3) gyro, rad/s."""
    if ref is None or post is None:
        return None
    g, w = np.asarray(g, np.float64), np.asarray(w, np.float64)
    gh = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
    w_perp = w - (w * gh).sum(1, keepdims=True) * gh
    w_g = _gyro_from_gravity(g, dt)
    turn = np.cross(g, w)
    step = np.linalg.norm(np.diff(g, axis=0) - (turn[1:] + turn[:-1]) / 2 * dt, axis=1)
    top = float(step[ref[0] : ref[1] - 1].max()) + 1e-9
    m_ref, m_post = g[ref[0] : ref[1]].mean(0), g[post[0] : post[1]].mean(0)
    cos = np.dot(m_ref, m_post) / (np.linalg.norm(m_ref) * np.linalg.norm(m_post) + 1e-12)
    rate = np.linalg.norm(w, axis=1)
    near = rate[max(0, post[0] - _steps(0.5, dt)) : min(post[1], post[0] + _steps(1.0, dt))]
    seg = step[search[0] : search[1] - 1]
    out = {
        "jump": float(seg.max(initial=0.0) / top),
        "isolation": _isolation(seg),
        "tilt_shift_deg": float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))),
        "gyro_peak": float(near.max() / (rate[ref[0] : ref[1]].max() + 1e-9)),
        "gyro_gain": None,
        "gyro_offset": None,
        "noise_ratio": None,
        "gyro_corr": None,
    }
    limit = 2.0 * float(np.linalg.norm(w_g[ref[0] : ref[1]], axis=1).max())
    fr, fp = _gyro_fit(w_g, w_perp, ref), _gyro_fit(w_g, w_perp, post, limit)
    if fr is not None and fp is not None:
        out["gyro_gain"] = fp[0] / max(fr[0], 1e-6)
        out["gyro_offset"] = float(np.linalg.norm(fp[1] - fr[1]))
        out["noise_ratio"] = fp[2] / max(fr[2], 1e-12)
        out["gyro_corr"] = fp[3] / max(fr[3], 1e-6)
    return out


def _lag_fit(q: np.ndarray, a: np.ndarray, seg, lags=range(13)) -> dict[str, Any]:
    """Best (R^2) lagged linear model ``q[t + lag] = alpha a[t] + beta`` on ``seg``."""
    lo, hi = seg
    best: dict[str, Any] = {}
    for lag in lags:
        if hi + lag > len(q):
            break
        X = np.c_[a[lo:hi], np.ones(hi - lo)]
        y = q[lo + lag : hi + lag]
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        r = y - X @ coef
        r2 = 1.0 - r.var() / (y.var() + 1e-12)
        if not best or r2 > best["r2"]:
            best = {"lag": lag, "coef": coef, "r2": float(r2), "rms": _rms(r)}
    return best


def _residual(fit: dict[str, Any], q: np.ndarray, a: np.ndarray, seg) -> np.ndarray:
    lo, hi = seg
    hi = min(hi, len(q) - fit["lag"])
    return q[lo + fit["lag"] : hi + fit["lag"]] - (fit["coef"][0] * a[lo:hi] + fit["coef"][1])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else 0.0


def tracking(obs, targets, ref, post, dt) -> dict[str, Any] | None:
    """A PD-driven joint follows its action target with a fixed lag. Per joint (``q_J`` and the
    action ``act_J``) a lagged linear model fitted on the reference window; on the after window:
    ``ratio`` (its error after / before), ``offset`` (mean error, in reference errors),
    ``offset_rad`` and ``lag_change`` (best lag after minus before, steps). Summaries:
    ``lag_change`` (median over joints the model fits well, R^2 >= 0.8: the loop got slower),
    ``early`` / ``late`` (median ratio in the first second and 2-6 s after the onset: a
    disturbance that passes) and ``mirrored`` (the left/right pair with the largest equal and
    opposite offsets: exchanged readings of mirrored joints) and ``common`` (the pair with the
    largest offset in the same direction on both sides: a load both legs must hold).

    ``targets``: joint -> (position column of ``obs``, (T,) action target of that joint)."""
    if not targets or ref is None or post is None:
        return None
    post = (post[0], min(post[1], len(obs) - 13))
    if post[1] - post[0] < 10:
        return None
    rows, res = [], {}
    for jn, (jq, act) in targets.items():
        q = obs[:, jq].astype(np.float64)
        a = np.asarray(act, np.float64)
        fit = _lag_fit(q, a, ref)
        r = _residual(fit, q, a, post)
        rms = fit["rms"] + 1e-9
        res[jn] = np.abs(r) / rms
        rows.append(
            {
                "name": jn,
                "ratio": _rms(r) / rms,
                "offset": float(r.mean() / rms),
                "offset_rad": float(r.mean()),
                "r2": fit["r2"],
                "lag_change": _lag_fit(q, a, post)["lag"] - fit["lag"],
            }
        )
    if not rows:
        return None
    good = [r["lag_change"] for r in rows if r["r2"] >= 0.8]
    by = {r["name"]: r for r in rows}
    mirrored = None
    for r in rows:
        o = by.get(_mirror(r["name"]) or "")
        if o is None or not r["name"].startswith("left"):
            continue
        a_, b_ = r["offset_rad"], o["offset_rad"]
        size = (
            min(abs(a_), abs(b_))
            if a_ * b_ < 0 and abs(a_ + b_) < 0.3 * (abs(a_) + abs(b_))
            else 0.0
        )
        if size > (mirrored or {}).get("size_rad", 0.0):
            mirrored = {
                "pair": [r["name"], o["name"]],
                "size_rad": size,
                "ratio": min(r["ratio"], o["ratio"]),
            }
    common = None
    for r in rows:
        o = by.get(_mirror(r["name"]) or "")
        if o is None or not r["name"].startswith("left") or r["offset_rad"] * o["offset_rad"] <= 0:
            continue
        size = min(abs(r["offset_rad"]), abs(o["offset_rad"]))
        if size > (common or {}).get("size_rad", 0.0):
            common = {"pair": [r["name"], o["name"]], "size_rad": size}
    m = np.stack([x[: min(len(x) for x in res.values())] for x in res.values()])
    med = np.median(m, axis=0)
    early = med[: _steps(1.0, dt)]
    late = med[_steps(2.0, dt) : _steps(6.0, dt)]
    rows.sort(key=lambda r: -r["ratio"])
    return {
        "joints": rows,
        "lag_change": float(np.median(good)) if len(good) >= 3 else None,
        "early": float(np.sqrt(np.mean(early**2))),
        "late": float(np.sqrt(np.mean(late**2))) if len(late) >= _steps(1.0, dt) else None,
        "mirrored": mirrored,
        "common": common,
    }


# --- Channels by role ---------------------------------------------------------------------------


def _axes(schema: ChannelSchema, role: str, axes: str) -> list[int] | None:
    """Columns of ``role`` for each of ``axes`` in that order, None unless every axis is there."""
    cols = []
    for a in axes:
        idx = schema.indices(role, axis=a)
        if idx.size != 1:
            return None
        cols.append(int(idx[0]))
    return cols


def _gravity(obs: np.ndarray, schema: ChannelSchema) -> np.ndarray | None:
    """(T, 3) gravity direction in the body frame: the ``gravity`` channels, or rotated from an
    ``orientation`` quaternion (w, x, y, z; body to world) when only that is declared."""
    cols = _axes(schema, "gravity", "xyz")
    if cols is not None:
        return obs[:, cols].astype(np.float64)
    cols = _axes(schema, "orientation", "wxyz")
    if cols is None:
        return None
    w, x, y, z = (obs[:, c].astype(np.float64) for c in cols)
    # third row of R(q), i.e. R^T applied to world down (0, 0, -1)
    return -np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1)


def action_targets(
    obs: np.ndarray,
    schema: ChannelSchema,
    actions: np.ndarray | None,
    action_names: list[str] | None,
) -> dict[str, tuple[int, np.ndarray]]:
    """Joint -> (position column, (T,) action target), for joints with a declared position and a
    declared ``last_action`` channel. The applied action of that channel's name is used when the
    log has it; otherwise the recorded last action itself (one step later, which the lagged fit
    absorbs)."""
    pos = schema.joints("joint_pos")
    last = schema.joints("last_action")
    names = schema.names
    col = {n: j for j, n in enumerate(action_names or [])}
    out = {}
    for joint, jl in last.items():
        if joint not in pos:
            continue
        if actions is not None and names[jl] in col:
            out[joint] = (pos[joint], actions[:, col[names[jl]]])
        else:
            out[joint] = (pos[joint], obs[:, jl])
    return out


def role_coverage(schema: ChannelSchema) -> dict[str, Any]:
    """Which roles the schema declares and which role-specific checks cannot run without others."""
    has = {r: schema.has(r) for r in ("joint_pos", "joint_vel", "gyro", "gravity", "orientation",
                                      "command", "last_action")}  # fmt: skip
    need = {
        "position_velocity": [r for r in ("joint_pos", "joint_vel") if not has[r]],
        "imu": [r for r in ("gyro",) if not has[r]]
        + ([] if has["gravity"] or has["orientation"] else ["gravity"]),
        "tracking": [r for r in ("joint_pos", "last_action") if not has[r]],
    }
    missing = sorted({r for rs in need.values() for r in rs} | ({"command"} - {r for r in has if has[r]}))
    return {
        "schema_source": schema.source,
        "declared": sorted(r for r, ok in has.items() if ok),
        "missing": missing,
        "not_run": {k: f"needs role(s) {', '.join(v)}" for k, v in need.items() if v},
    }


def physical_checks(
    obs: np.ndarray,
    schema: ChannelSchema,
    actions: np.ndarray | None,
    action_names: list[str] | None,
    dt: float,
    detection: int,
    onset: int,
) -> dict[str, Any]:
    """All checks of one episode. ``obs``: (T, D) physical units, columns as ``schema``.

    A check is ``None`` where it cannot run: its roles are missing (then ``roles.not_run`` names
    them) or the reference window is under 1.5 s (e.g. an alarm at the start)."""
    names = schema.names
    if obs.shape[1] != len(names):
        raise ValueError(f"obs has {obs.shape[1]} channels, the schema {len(names)}")
    a, ref, post, search = check_windows(len(obs), detection, onset, dt)
    sensors = [j for j, c in enumerate(schema.channels) if c.role not in NON_SENSOR_ROLES]
    pos, vel = schema.joints("joint_pos"), schema.joints("joint_vel")
    pairs = [(jn, pos[jn], vel[jn]) for jn in pos if jn in vel]
    w_cols = _axes(schema, "gyro", "xyz")
    g = _gravity(obs, schema)
    coverage = role_coverage(schema)
    if w_cols is None or g is None:
        coverage["not_run"].setdefault("imu", "needs gyro x/y/z and gravity x/y/z (or orientation w/x/y/z)")
    if not pairs:
        coverage["not_run"].setdefault("position_velocity", "needs joint_pos and joint_vel of the same joints")
    targets = action_targets(obs, schema, actions, action_names)
    if not targets:
        coverage["not_run"].setdefault("tracking", "needs joint_pos and last_action of the same joints")
    return _rounded(
        {
            "reference_steps": list(ref) if ref else None,
            "after_steps": list(post) if post else None,
            "roles": coverage,
            "frozen": frozen_channels(obs, names, sensors, max(a, 1)),
            "replayed": replayed_readings(obs, sensors, 0),
            "position_velocity": position_velocity(obs, pairs, dt, ref, post, search) if pairs else None,
            "imu": imu_consistency(g, obs[:, w_cols], dt, ref, post, search)
            if w_cols is not None and g is not None
            else None,
            "tracking": _with_body_parts(tracking(obs, targets, ref, post, dt), schema),
        }
    )


def _with_body_parts(tr: dict[str, Any] | None, schema: ChannelSchema) -> dict[str, Any] | None:
    """Each tracked joint with the body part its position channel declares."""
    if tr is None:
        return None
    pos = schema.joints("joint_pos")
    for r in tr["joints"]:
        r["body_part"] = schema.channels[pos[r["name"]]].body_part
    return tr


def _rounded(x: Any, digits: int = 4) -> Any:
    """JSON-ready copy: floats rounded (non-finite ones to None), containers recursed."""
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_rounded(v, digits) for v in x]
    if isinstance(x, (float, np.floating)):
        return round(float(x), digits) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x
