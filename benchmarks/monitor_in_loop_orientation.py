"""Error of the kinematic orientation estimate against the simulator's ground truth, and its cost.

Run (the numbers in docs/monitor.md, "The kinematic orientation estimate")::

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/monitor_in_loop_orientation.py --out runs/orientation

Nominal walks ``episode_seed(--nominal-seed, i)`` and, per IMU fault category, the walks of the
closed-loop benchmark (``episode_seed(--seed, 1000 k + i)``, k the category's index in
``monitor_in_loop.SENSOR_FAULTS``) whose fault hits the IMU (every ``imu_frame``; ``frozen_sensor``
on the IMU; ``sensor_bias`` on the gyro). Each walk is recorded once without a monitor; the
estimate is replayed on its observations:

* ``trusted``: the estimate as it runs before any alarm (it reads the IMU);
* ``named``: told from the onset that the IMU is faulty, the filter's gravity; ``named_out``:
  what substitution feeds the policy then (the gravity reading where it was judged consistent);
* ``kinematic``: the joints alone (the gyro ignored throughout; a frozen gyro is treated so);
* ``reading``: the IMU's own (faulted) reading, and ``upright``: assuming a level pelvis.

Errors: the angle between the estimated and the true gravity direction in the pelvis frame
(degrees) and the norm of the rate error (rad/s), over all steps of the nominal walks and, for
faults, from the onset to 0.5 s before the fall (or the end): while the robot falls its feet leave
the ground and no flat-foot estimate holds. Cost: process CPU time per ``step`` (the machine is
shared; wall time is reported beside it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

IMU_TARGETS = {"imu_frame": None, "frozen_sensor": "imu", "sensor_bias": "gyro"}


def _truth(rec):
    from rapt.sim._math import projected_gravity

    q = rec.base_state[:, 3:7].astype(np.float64)
    return np.array([projected_gravity(x) for x in q]), rec.base_state[:, 10:13].astype(np.float64)


def replay(est, obs: np.ndarray, named_from: int | None, kinematic: bool = False,
           output: bool = False):  # fmt: skip
    """(T, 3) gravity, (T, 3) rate of the estimate replayed on ``obs``; CPU and wall s per step.
    The gravity is the filter's own (``est.gravity``), or with ``output`` what ``step`` returns
    (with the IMU named, the gravity reading itself when it was judged consistent)."""
    est.reset()
    g, w = np.zeros((len(obs), 3)), np.zeros((len(obs), 3))
    if kinematic:  # a constant IMU reads as frozen: the kinematics alone
        obs = obs.copy()
        obs[:, est.gyro_idx] = 0.0
        obs[:, est.grav_idx] = (0.0, 0.0, -1.0)
    c0, w0 = time.process_time(), time.perf_counter()
    for t, o in enumerate(obs):
        trusted = (named_from is None or t < named_from) and not kinematic
        gg, ww = est.step(o, trusted)
        g[t], w[t] = gg if output else est.gravity, ww
    n = max(1, len(obs))
    return g, w, (time.process_time() - c0) / n, (time.perf_counter() - w0) / n


def _stats(errs: list[np.ndarray]) -> dict:
    e = np.concatenate(errs) if errs else np.zeros(0)
    if e.size == 0:
        return {"steps": 0}
    return {"steps": int(e.size), "median": float(np.median(e)), "p99": float(np.percentile(e, 99)),
            "max": float(e.max())}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/orientation")
    ap.add_argument("--nominal", type=int, default=12)
    ap.add_argument("--per-fault", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=5101)
    ap.add_argument("--nominal-seed", type=int, default=5103)
    a = ap.parse_args()
    from monitor_in_loop import SENSOR_FAULTS

    from rapt.monitor.orientation import gravity_error_deg
    from rapt.sim import Simulator
    from rapt.sim.collect import episode_seed
    from rapt.sim.safety import orientation_estimate

    sim = Simulator("velocity", "ppo")
    est = orientation_estimate(sim)
    cases = [("none", episode_seed(a.nominal_seed, i)) for i in range(a.nominal)]
    for f in IMU_TARGETS:
        k = SENSOR_FAULTS.index(f)
        cases += [(f, episode_seed(a.seed, k * 1000 + i)) for i in range(a.per_fault)]
    modes = ("trusted", "named", "named_out", "kinematic", "reading", "upright")
    acc: dict = {}
    cost = {"cpu_us": [], "wall_us": []}
    walks = []
    t0 = time.time()
    for fault, seed in cases:
        rec = sim.run(seed, a.seconds, fault=None if fault == "none" else fault)
        p = rec.meta["fault_params"] if fault != "none" else {}
        if fault != "none" and IMU_TARGETS[fault] not in (None, p.get("target")):
            continue
        true_g, true_w = _truth(rec)
        onset = 0 if fault == "none" else int(rec.onset)
        end = len(rec.obs) if rec.fall_step < 0 else max(onset, rec.fall_step - 25)
        sl = slice(onset, end)
        out = {}
        out["trusted"] = replay(est, rec.obs, None)
        out["named"] = replay(est, rec.obs, onset if fault != "none" else 0)
        out["named_out"] = replay(est, rec.obs, onset if fault != "none" else 0, output=True)
        out["kinematic"] = replay(est, rec.obs, None, kinematic=True)
        cost["cpu_us"].append(out["trusted"][2] * 1e6)
        cost["wall_us"].append(out["trusted"][3] * 1e6)
        out["reading"] = (rec.obs[:, 3:6].astype(np.float64), rec.obs[:, 0:3].astype(np.float64))
        out["upright"] = (np.tile([0.0, 0.0, -1.0], (len(rec.obs), 1)), np.zeros((len(rec.obs), 3)))
        row = {"fault": fault, "seed": int(seed), "onset": onset, "fall_step": int(rec.fall_step),
               "fault_params": p}  # fmt: skip
        for m in modes:
            g, w = out[m][0], out[m][1]
            eg = gravity_error_deg(g[sl], true_g[sl])
            ew = np.linalg.norm(w[sl] - true_w[sl], axis=1)
            acc.setdefault((fault, m, "g"), []).append(eg)
            acc.setdefault((fault, m, "w"), []).append(ew)
            if eg.size:
                row[m] = {"grav_median": float(np.median(eg)), "grav_p99": float(np.percentile(eg, 99)),
                          "rate_median": float(np.median(ew))}  # fmt: skip
        walks.append(row)
        print(f"{fault} seed {seed}: " + " ".join(
            f"{m}={row[m]['grav_median']:.2f}/{row[m]['grav_p99']:.2f}" for m in modes if m in row),
            flush=True)  # fmt: skip
    table = {}
    for fault in dict.fromkeys(f for f, _ in cases):
        n = sum(w["fault"] == fault for w in walks)
        table[fault] = {"walks": n}
        for m in modes:
            table[fault][m] = {"gravity_deg": _stats(acc.get((fault, m, "g"), [])),
                               "rate_rad_s": _stats(acc.get((fault, m, "w"), []))}  # fmt: skip
    res = {"args": vars(a), "wall_s": round(time.time() - t0, 1), "table": table,
           "step_cpu_us_median": float(np.median(cost["cpu_us"])),
           "step_wall_us_median": float(np.median(cost["wall_us"])), "walks": walks}  # fmt: skip
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=1))
    print(f"\nstep cost: median {res['step_cpu_us_median']:.1f} us CPU "
          f"({res['step_wall_us_median']:.1f} us wall) per step")  # fmt: skip
    print(f"{'fault':14s} {'walks':>5s} {'mode':10s} {'grav med':>8s} {'p99':>6s} {'max':>6s} "
          f"{'rate med':>8s} {'p99':>6s}")  # fmt: skip
    for fault, e in table.items():
        for m in modes:
            g, w = e[m]["gravity_deg"], e[m]["rate_rad_s"]
            if g["steps"]:
                print(f"{fault:14s} {e['walks']:5d} {m:10s} {g['median']:8.2f} {g['p99']:6.2f} "
                      f"{g['max']:6.1f} {w['median']:8.3f} {w['p99']:6.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
