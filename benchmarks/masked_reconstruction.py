"""A dropped channel, rebuilt three ways: open loop, and by a model trained with channel masking.

Run (the table in docs/monitor.md)::

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/masked_reconstruction.py \\
        --plain runs/inloop/checkpoint --masked runs/inloop_mask/checkpoint --out runs/masked

On held-out nominal G1 walks (``--walks`` 20-s walks from base ``--seed``, collected here) one
channel group at a time is taken away at ``--drop-at`` for ``--drop-s`` seconds, and the monitor
has to supply it, as substitution does:

* ``open loop``: the plain model (``--plain``) is fed its own prediction for the group;
* ``masked, open loop``: the model trained with channel masking (``--masked``) is fed its own
  prediction (``SubstitutionConfig(reconstruct=False)``);
* ``masked, marked missing``: the same model is told the group is missing (``missing=``, the
  default ``reconstruct=True``): cross-channel reconstruction.

The error is the prediction's, against the recorded reading, in units of each channel's nominal
standard deviation (RMS over the group's channels and the walks), in three horizons after the
drop; for the IMU also the gravity direction's error in degrees. Then both checkpoints score the
same labelled walks (``--faulted`` faulted walks of every category from ``--fault-seed`` and
``--walks`` nominal ones) with :func:`rapt.evaluate.report.evaluate`: what masking costs in
detection. Last, the cost of a monitor step on the masked checkpoint with nothing missing and
with the IMU missing.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

HORIZONS_S = ((0.0, 0.2), (0.2, 1.0), (1.0, 5.0))
GROUPS = {
    "IMU (gyro, gravity)": ("base_ang_vel_x", "base_ang_vel_y", "base_ang_vel_z", "proj_grav_x",
                            "proj_grav_y", "proj_grav_z"),
    "left hip pitch (q, dq)": ("q_left_hip_pitch", "dq_left_hip_pitch"),
    "right knee (q, dq)": ("q_right_knee", "dq_right_knee"),
    "left ankle pitch (q, dq)": ("q_left_ankle_pitch", "dq_left_ankle_pitch"),
}
MODES = ("open loop", "masked, open loop", "masked, marked missing")


def _gravity_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def drop_errors(scorer, obs: np.ndarray, act: np.ndarray, idx: np.ndarray, start: int, steps: int,
                mark_missing: bool) -> np.ndarray:
    """(steps, |idx|) prediction minus reading, physical units, while ``idx`` is supplied by the
    model from ``start`` on."""
    st = scorer.init_state(1)
    missing = np.zeros((1, obs.shape[1]), bool)
    missing[0, idx] = True
    err = np.zeros((steps, len(idx)), np.float64)
    for t in range(start + steps):
        x = obs[t : t + 1].copy()
        miss = None
        if t >= start:
            pred = st.pred_mu[0] * scorer.std + scorer.mean
            err[t - start] = pred[idx] - obs[t, idx]
            x[0, idx] = pred[idx]
            miss = missing if mark_missing else None
        scorer.step(x, act[t : t + 1], st, missing=miss)
    return err


def walks(path: Path, n: int, seed: int, faults: str, workers: int):
    """``n`` 20-s G1 walks from base ``seed``, collected once and kept at ``path``."""
    from rapt.data import Episodes
    from rapt.sim.collect import collect

    if path.exists():
        return Episodes.load(path)
    eps = collect("velocity", "ppo", episodes=n, seconds=20.0, faults=faults, workers=workers,
                  seed=seed)  # fmt: skip
    eps.save(path)
    return eps


def step_cost(path: str, nominal, steps: int = 2000) -> dict:
    """Median and p99 wall time of ``Monitor.step`` (µs) on the masked checkpoint: nothing missing
    (the default backend) and the IMU marked missing (the numpy path)."""
    from rapt.monitor import Monitor

    o, ac = nominal.obs[0], nominal.actions[0]
    miss = np.zeros(o.shape[1], bool)
    miss[[nominal.dim_names.index(c) for c in GROUPS["IMU (gyro, gravity)"]]] = True
    out = {}
    for name, m in (("nothing missing", None), ("IMU missing", miss)):
        mon = Monitor.from_checkpoint(path)
        times = []
        for t in range(steps):
            k = t % len(o)
            if k == 0:
                mon.reset()
            t0 = time.perf_counter()
            mon.step(o[k], ac[k], missing=m)
            times.append(time.perf_counter() - t0)
        us = np.array(times[100:]) * 1e6
        out[f"{name} ({mon.backend})"] = [round(float(np.median(us)), 1),
                                          round(float(np.percentile(us, 99)), 1)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plain", required=True, help="calibrated checkpoint, no channel masking")
    ap.add_argument("--masked", required=True, help="calibrated checkpoint trained with --channel-mask")
    ap.add_argument("--out", default="runs/masked")
    ap.add_argument("--walks", type=int, default=12)
    ap.add_argument("--seed", type=int, default=5107)
    ap.add_argument("--faulted", type=int, default=60)
    ap.add_argument("--fault-seed", type=int, default=5109)
    ap.add_argument("--drop-at", type=float, default=6.0)
    ap.add_argument("--drop-s", type=float, default=5.0)
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()

    from rapt.checkpoint import Checkpoint
    from rapt.data import Episodes
    from rapt.evaluate.report import evaluate
    from rapt.monitor.scorer import Scorer

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    nominal = walks(out / f"nominal_{a.walks}_seed{a.seed}.npz", a.walks, a.seed, "none", a.workers)
    plain, masked = Checkpoint.load(a.plain), Checkpoint.load(a.masked)
    if not masked.model.channel_mask:
        raise SystemExit(f"{a.masked}: not trained with channel masking (train with --channel-mask)")
    runs = {"open loop": (Scorer(plain), False), "masked, open loop": (Scorer(masked), False),
            "masked, marked missing": (Scorer(masked), True)}
    names = nominal.dim_names
    start, steps = int(round(a.drop_at / nominal.dt)), int(round(a.drop_s / nominal.dt))
    sd = np.concatenate(nominal.obs).std(axis=0)
    table: dict = {}
    for group, chans in GROUPS.items():
        idx = np.array([names.index(c) for c in chans])
        for mode, (scorer, mark) in runs.items():
            errs = [drop_errors(scorer, o, ac, idx, start, steps, mark)
                    for o, ac in zip(nominal.obs, nominal.actions) if len(o) >= start + steps]
            e = np.stack(errs)  # (walks, steps, channels)
            row = {}
            for lo, hi in HORIZONS_S:
                sl = slice(int(lo / nominal.dt), int(hi / nominal.dt))
                row[f"{lo:g}-{hi:g} s"] = float(np.sqrt(np.mean((e[:, sl] / sd[idx]) ** 2)))
                if group.startswith("IMU"):
                    g = [names.index(c) for c in chans[3:]]
                    pred = np.stack([o[start : start + steps, g] for o in nominal.obs
                                     if len(o) >= start + steps]) + e[:, :, 3:]  # fmt: skip
                    true = pred - e[:, :, 3:]
                    row[f"gravity deg {lo:g}-{hi:g} s"] = float(np.median(_gravity_deg(pred[:, sl], true[:, sl])))
            row["walks"] = len(errs)
            table.setdefault(group, {})[mode] = row
            print(group, mode, {k: round(v, 3) for k, v in row.items()}, flush=True)
    faulted = walks(out / f"faulted_{a.faulted}_seed{a.fault_seed}.npz", a.faulted,
                    a.fault_seed, "all", a.workers)  # fmt: skip
    labelled = Episodes.concat([nominal, faulted])
    detection = {}
    for name, ck in (("plain", plain), ("masked", masked)):
        r = evaluate(ck, labelled)
        detection[name] = {k: r[k] for k in ("episode_auroc", "step_auroc", "operating_point",
                                             "per_fault")}  # fmt: skip
        print(name, "episode AUROC", round(r["episode_auroc"], 4), "operating point",
              r["operating_point"], flush=True)
    cost = step_cost(a.masked, nominal)
    print("step cost (us, median / p99):", cost, flush=True)
    res = {"args": vars(a), "reconstruction": table, "detection": detection, "step_cost_us": cost,
           "wall_s": round(time.time() - t0, 1)}
    (out / "results.json").write_text(json.dumps(res, indent=1, default=float))
    print(f"written {out / 'results.json'} in {res['wall_s']} s")


if __name__ == "__main__":
    main()
