"""Falls with and without the monitor in the loop of the G1: no monitor, ``stand``, ``substitute``.

Run (the table in docs/monitor.md)::

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/monitor_in_loop.py --out runs/inloop

Without ``--checkpoint`` it first trains the monitor it uses (``benchmarks/monitor_in_loop_train.py``:
``--train-nominal`` nominal 20-s walks from ``--train-seed``, cpu preset, forward dynamics). Then
every walk is run once per response with the same seed (same fault, onset, severity, commands and
noise): ``none`` (no monitor), ``stand`` (zero-velocity command after the first alarm) and
``substitute`` (sensor-fault accommodation, :mod:`rapt.monitor.substitute`; optionally ``auto``,
the response by cause). ``substitute_estimate`` and ``auto_estimate`` are ``substitute`` and
``auto`` with the IMU channels taken from the kinematic orientation estimate
(:mod:`rapt.monitor.orientation`, substitution by source) instead of the prediction; their rows
keep the estimate's gravity-direction error against the ground truth on the steps the IMU was
substituted. ``compensate``, ``compensate_first_order`` and ``stand_compensate``
(:data:`LATENCY_RESPONSES`) bring late readings to the present for the policy
(:mod:`rapt.monitor.latency`). With ``--channel-mask`` the monitor is trained with channel
masking, and substitution marks the substituted channels missing (cross-channel
reconstruction); a response ending in ``_openloop`` feeds that monitor its own prediction
instead (``SubstitutionConfig(reconstruct=False)``). Faulted walk ``i`` of category ``k`` (its place in :data:`SENSOR_FAULTS`, else in
``--faults``) has the seed ``episode_seed(--seed, k * 1000 + i)``, nominal walk ``i`` ``episode_seed(--nominal-seed, i)``.
Per walk the JSON keeps the fall step, the first alarm, the first substitution, the escalation,
the substituted channels and the fault parameters, so a category that is not helped can be read
from its traces. Tracking error: the heading-frame horizontal velocity minus the command (m/s),
over the steps with a substitution, next to the same steps of the walk without a monitor.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SENSOR_FAULTS = ("frozen_sensor", "imu_frame", "sensor_bias", "obs_swap", "obs_latency")
"""The sensor categories the issue targets (``--faults all``: every category)."""
_SIM = {}
LATENCY_RESPONSES = {
    "compensate": {"response": "compensate", "latency": "model"},
    "compensate_first_order": {"response": "compensate", "latency": "first_order"},
    "stand_compensate": {"response": "stand", "latency": "model"},
}
"""Responses with latency compensation (:mod:`rapt.monitor.latency`): the policy gets the late
reading brought to the present by the monitor's model (Smith predictor) or to first order, with
no other response, or with ``stand``."""


def _category(fault: str, k: int) -> int:
    """The seed index of a category: its place in :data:`SENSOR_FAULTS` (so a run of some of
    them has the seeds of the full run), else its place in ``--faults``."""
    return SENSOR_FAULTS.index(fault) if fault in SENSOR_FAULTS else k


def _heading_error(rec) -> np.ndarray:
    """(T,) |v_xy in the heading frame - commanded v_xy| (m/s), from the ground-truth base state."""
    q, v = rec.base_state[:, 3:7].astype(np.float64), rec.base_state[:, 7:9].astype(np.float64)
    w, x, y, z = q.T
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    c, s = np.cos(yaw), np.sin(yaw)
    vh = np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=1)
    return np.linalg.norm(vh - rec.obs[:, 6:8], axis=1)


def _worker(ckpt: str, responses: tuple[str, ...]):
    from rapt.monitor import Monitor
    from rapt.monitor.substitute import SubstitutionConfig
    from rapt.sim import Simulator
    from rapt.sim.safety import MonitorInTheLoop

    sim = Simulator("velocity", "ppo")
    guards = {}
    for r in responses:
        if r == "none":
            continue
        base = r.removesuffix("_openloop")
        kw = {"response": base.removesuffix("_estimate")}
        if base.endswith("_estimate"):  # substitution by source: the IMU from the kinematics
            kw["estimate"] = True
        if r.endswith("_openloop"):  # a channel-mask monitor fed its own prediction instead
            kw["substitution"] = SubstitutionConfig(reconstruct=False)
        if r == "substitute_joints":  # the IMU left alone: only joint encoders are substituted
            kw = {"response": "substitute",
                  "substitution": SubstitutionConfig(roles=("joint_pos", "joint_vel"))}
        if r in LATENCY_RESPONSES:  # observation latency brought back to the present
            kw = dict(LATENCY_RESPONSES[r])
        guards[r] = g = MonitorInTheLoop(Monitor.from_checkpoint(ckpt), sim, **kw)
        if g.sub is not None and g.sub.estimate is not None:
            _log_estimate(g, sim)
    return sim, guards


def _log_estimate(guard, sim) -> None:
    """Keep, per step, whether the IMU was trusted and the estimate's gravity error (degrees)."""
    from rapt.monitor.orientation import gravity_error_deg
    from rapt.sim._math import projected_gravity

    est, update = guard.sub.estimate, guard.sub.estimate.update
    guard.estimate_log = []

    def logged(obs, trusted, out):
        update(obs, trusted, out)
        true = projected_gravity(sim.data.qpos[3:7])  # the state the reading was taken in
        guard.estimate_log.append((trusted, float(gravity_error_deg(est.gravity_out, true))))

    est.update = logged


def run_walk(job: tuple) -> dict:
    """All responses on one seed; returns its row."""
    ckpt, responses, fault, seed, seconds = job
    key = (ckpt, responses)
    if key not in _SIM:
        _SIM[key] = _worker(ckpt, responses)
    sim, guards = _SIM[key]
    row: dict = {"fault": fault, "seed": int(seed)}
    base_err = None
    for r in responses:
        t0 = time.perf_counter()
        guard = guards.get(r)
        if hasattr(guard, "estimate_log"):
            guard.estimate_log.clear()
        rec = sim.run(seed, seconds, fault=fault, on_step=guard)
        out = {"fall_step": int(rec.fall_step), "steps": len(rec.obs),
               "wall_s": round(time.perf_counter() - t0, 2)}  # fmt: skip
        err = _heading_error(rec)
        row.setdefault("onset", int(rec.onset))
        row.setdefault("fault_params", rec.meta["fault_params"])
        if r == "none":
            base_err = err
            out["tracking_error"] = float(err.mean())
        if guard is not None:
            out["alarm_step"] = guard.alarm_step
            out["mode"] = guard.mode
            out["escalation_step"] = guard.escalation_step
            if guard.latency is not None:
                out["latency_step"] = guard.latency_step
                out["latency_lag"] = guard.latency.lag
            if guard.cause is not None:
                out["cause"] = guard.cause[0]
                out["cause_evidence"] = guard.cause[1]
            if guard.sub is not None:
                sub = guard.steps_substituted
                out["first_substitution"] = guard.first_substitution
                out["substituted_steps"] = int(sub.sum())
                out["escalated"] = guard.sub.escalated
                out["channels"] = [n for n, e in zip(guard.sub.dim_names, guard.sub.ever) if e]
                log = getattr(guard, "estimate_log", [])
                named = [e for trusted, e in log if not trusted]
                if named:  # the estimate's error while it replaced the IMU
                    out["orientation_error_named"] = [float(np.median(named)),
                                                      float(np.percentile(named, 99))]  # fmt: skip
                    out["orientation_error_named_steps"] = len(named)
                if sub.any():
                    out["tracking_error_substituted"] = float(err[sub].mean())
                    n = min(len(base_err), len(sub)) if base_err is not None else 0
                    same = sub[:n]
                    if same.any():
                        out["tracking_error_same_steps_without"] = float(base_err[:n][same].mean())
        row[r] = out
    return row


def summarise(rows: list[dict], responses: tuple[str, ...]) -> dict:
    table = {}
    for fault in dict.fromkeys(r["fault"] for r in rows):
        rs = [r for r in rows if r["fault"] == fault]
        entry = {"walks": len(rs), "seeds": [r["seed"] for r in rs]}
        for resp in responses:
            entry[f"falls_{resp}"] = sum(r[resp]["fall_step"] >= 0 for r in rs)
            if resp != "none":
                entry[f"alarms_{resp}"] = sum(r[resp]["alarm_step"] is not None for r in rs)
        for resp in (x for x in responses if x.endswith("_estimate")):
            e = [r[resp]["orientation_error_named"] for r in rs if "orientation_error_named" in r[resp]]
            entry[f"orientation_error_named_median_{resp}"] = float(np.median([x[0] for x in e])) if e else None
            entry[f"orientation_error_named_p99_{resp}"] = float(np.median([x[1] for x in e])) if e else None
        for resp in (x for x in responses if x.startswith("substitute")):
            s = [r[resp] for r in rs]
            if resp != "substitute":
                entry[f"substituted_walks_{resp}"] = sum(x.get("substituted_steps", 0) > 0 for x in s)
                continue
            entry["substituted_walks"] = sum(x.get("substituted_steps", 0) > 0 for x in s)
            entry["escalated_walks"] = sum(x.get("escalation_step") is not None for x in s)
            te = [x["tracking_error_substituted"] for x in s if "tracking_error_substituted" in x]
            tb = [x["tracking_error_same_steps_without"] for x in s
                  if "tracking_error_same_steps_without" in x]  # fmt: skip
            entry["tracking_error_substituted"] = float(np.mean(te)) if te else None
            entry["tracking_error_same_steps_without"] = float(np.mean(tb)) if tb else None
        if "none" in responses:
            entry["tracking_error_none"] = float(np.mean([r["none"]["tracking_error"] for r in rs]))
        table[fault] = entry
    return table


def print_table(table: dict, responses: tuple[str, ...]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="monitor in the loop of the G1 (20 s walks)")
    cols = ["fault", "walks", *(f"falls {r}" for r in responses),
            *(f"alarms {r}" for r in responses if r != "none"), "substituted", "escalated",
            "track err subst.", "same steps, no monitor"]  # fmt: skip
    for c in cols:
        t.add_column(c, justify="right")

    def f(x):
        return "-" if x is None else f"{x:.2f}" if isinstance(x, float) else str(x)

    for fault, e in table.items():
        t.add_row(fault, str(e["walks"]), *(str(e[f"falls_{r}"]) for r in responses),
                  *(str(e[f"alarms_{r}"]) for r in responses if r != "none"),
                  f(e.get("substituted_walks")), f(e.get("escalated_walks")),
                  f(e.get("tracking_error_substituted")),
                  f(e.get("tracking_error_same_steps_without")))  # fmt: skip
    Console(width=200).print(t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="a calibrated G1 walking monitor (default: train one)")
    ap.add_argument("--out", default="runs/inloop")
    ap.add_argument("--train-nominal", type=int, default=140)
    ap.add_argument("--train-seed", type=int, default=4813)
    ap.add_argument("--channel-mask", action="store_true",
                    help="train the monitor with channel masking (cross-channel reconstruction)")
    ap.add_argument("--faults", default=",".join(SENSOR_FAULTS))
    ap.add_argument("--per-fault", type=int, default=20)
    ap.add_argument("--nominal", type=int, default=20)
    ap.add_argument("--seed", type=int, default=5101)
    ap.add_argument("--nominal-seed", type=int, default=5103)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--responses", default="none,stand,substitute")
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = a.checkpoint
    if ckpt is None:
        from monitor_in_loop_train import train_monitor

        ckpt = str(train_monitor(out, a.train_nominal, a.train_seed, a.seconds,
                                 channel_mask=a.channel_mask))  # fmt: skip
    from rapt.sim.collect import episode_seed

    responses = tuple(a.responses.split(","))
    from rapt.sim import FAULTS

    faults = FAULTS if a.faults == "all" else a.faults.split(",")
    jobs = []  # round robin over the categories, so a partial run is balanced
    for i in range(max(a.per_fault, a.nominal)):
        if i < a.nominal:
            jobs.append((ckpt, responses, "none", episode_seed(a.nominal_seed, i), a.seconds))
        if i < a.per_fault:
            jobs += [(ckpt, responses, f, episode_seed(a.seed, _category(f, k) * 1000 + i),
                      a.seconds) for k, f in enumerate(faults)]  # fmt: skip
    rows_path = out / "walks.jsonl"  # one line per finished seed: an interrupted run resumes
    done = {}
    if rows_path.exists():
        for line in rows_path.read_text().splitlines():
            r = json.loads(line)
            done[(r["fault"], r["seed"])] = r
    todo = [j for j in jobs if (j[2], int(j[3])) not in done]
    t0 = time.time()
    with rows_path.open("a") as fh:
        ex = ProcessPoolExecutor(a.workers) if a.workers > 1 else None
        results = ex.map(run_walk, todo) if ex else map(run_walk, todo)
        for n, r in enumerate(results, 1):
            done[(r["fault"], r["seed"])] = r
            fh.write(json.dumps(r) + "\n")
            fh.flush()
            print(f"{n}/{len(todo)} {r['fault']} seed {r['seed']}: falls "
                  + " ".join(f"{x}={r[x]['fall_step'] >= 0:d}" for x in responses), flush=True)
        if ex:
            ex.shutdown()
    rows = [done[(j[2], int(j[3]))] for j in jobs]
    table = summarise(rows, responses)
    print_table(table, responses)
    res = {"checkpoint": ckpt, "args": vars(a), "wall_s": round(time.time() - t0, 1),
           "table": table, "walks": rows}  # fmt: skip
    (out / "results.json").write_text(json.dumps(res, indent=1))
    print(f"{len(jobs)} seeds x {len(responses)} responses in {res['wall_s']} s; "
          f"per-walk traces in {out / 'results.json'}")


if __name__ == "__main__":
    main()
