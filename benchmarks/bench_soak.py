"""Soak: a million streaming monitor steps with a reset every 1000; memory, latency, drift.

Run: ``python benchmarks/bench_soak.py [--steps 1000000] [--checkpoint DIR] [--json OUT]``.

Without ``--checkpoint`` a tiny forward-dynamics monitor is trained inline (50 updates) on the
synthetic oscillators. The stream cycles through 20 nominal and 20 faulty synthetic episodes, cut
into 1000-step segments, calling ``Monitor.reset()`` at each segment start as a robot would at each
new episode. Reported:

- RSS (resident memory from /proc/self/status) after warm-up, every 10 % of the run, and at the end;
- per-step latency of ``Monitor.step`` (perf_counter_ns around the call): p50, p99, p99.9, max,
  and the same percentiles of the thread's CPU time per step (thread_time_ns), which leaves out the
  time the process waited for a core on a shared machine;
- drift: the first segment is scored again after the run, on the same monitor, and its scores and
  risks must be bit-identical to the first pass.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def tiny_checkpoint(out_dir: str) -> str:
    """Train and calibrate a tiny forward-dynamics monitor; returns its directory."""
    from rapt.data.synthetic import generate_oscillators
    from rapt.model import preset
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    train, calib = generate_oscillators(24, 6.0, seed=1), generate_oscillators(16, 6.0, seed=2)
    cfg = preset("tiny", train.obs_dim, train.action_dim, objective="forward_dynamics")
    ckpt = train_model(
        train.select(range(20)),
        train.select(range(20, 24)),
        cfg,
        TrainConfig(max_updates=50, eval_every=100, batch_size=16, seed=0),
        progress=False,
    )
    ckpt, _ = calibrate_checkpoint(ckpt, calib)
    return str(ckpt.save(os.path.join(out_dir, "soak_ckpt")))


def stream_data(dim_names: list[str], segment: int):
    """(S, segment, D) obs and (S, segment, A) actions: synthetic episodes cut into segments."""
    from rapt.data import Episodes
    from rapt.data.synthetic import generate_oscillators

    eps = Episodes.concat(
        [generate_oscillators(20, 20.0, seed=7), generate_oscillators(20, 20.0, "all", seed=8)]
    )
    if eps.dim_names != dim_names:
        sys.exit(
            f"--checkpoint expects dimensions {dim_names[:4]}...; the soak streams the "
            "synthetic oscillators: pass a checkpoint trained on them, or none"
        )
    obs = np.concatenate(eps.obs)
    act = np.concatenate(eps.actions)
    n = obs.shape[0] // segment
    return (obs[: n * segment].reshape(n, segment, -1), act[: n * segment].reshape(n, segment, -1))


def run_segment(mon, obs, act, lat, cpu, at: int) -> np.ndarray:
    """Stream one segment after a reset; returns (T, D + 1) scores and risk.

    Fills ``lat`` with wall-clock and ``cpu`` with this thread's CPU nanoseconds per step: on a
    shared machine the wall tail includes time the process was not scheduled, the CPU tail not.
    """
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    out = np.empty((obs.shape[0], obs.shape[1] + 1))
    mon.reset()
    for t in range(obs.shape[0]):
        c0 = cpu_clock()
        t0 = clock()
        v = mon.step(obs[t], act[t])
        lat[at + t] = clock() - t0
        cpu[at + t] = cpu_clock() - c0
        out[t, :-1] = v.scores
        out[t, -1] = v.risk
    return out


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--reset-every", type=int, default=1000)
    p.add_argument(
        "--checkpoint", default=None, help="calibrated checkpoint dir (default: train a tiny one)"
    )
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)

    from rapt.monitor import Monitor

    with tempfile.TemporaryDirectory() as tmp:
        path = args.checkpoint or tiny_checkpoint(tmp)
        mon = Monitor.from_checkpoint(path)
        seg = args.reset_every
        obs, act = stream_data(mon.dim_names, seg)
        n_seg = max(1, args.steps // seg)
        steps = n_seg * seg
        # written now (np.zeros pages are mapped lazily) so filling them does not grow RSS mid-run
        lat, cpu = np.empty(steps + seg, np.int64), np.empty(steps + seg, np.int64)
        lat.fill(0)
        cpu.fill(0)
        first = run_segment(mon, obs[0], act[0], lat, cpu, steps)  # warm-up and drift reference
        rss = [(0, rss_mib())]
        t_start = time.perf_counter()
        for k in range(n_seg):
            run_segment(mon, obs[k % len(obs)], act[k % len(obs)], lat, cpu, k * seg)
            if (k + 1) % max(1, n_seg // 10) == 0:
                rss.append(((k + 1) * seg, rss_mib()))
        wall = time.perf_counter() - t_start
        last = run_segment(mon, obs[0], act[0], lat, cpu, steps)
    lat_us, cpu_us = lat[:steps] / 1000.0, cpu[:steps] / 1000.0
    pct = (("p50", 50), ("p99", 99), ("p99.9", 99.9))
    res = {
        "steps": steps,
        "reset_every": seg,
        "checkpoint": args.checkpoint or "tiny forward-dynamics, trained inline (50 updates)",
        "wall_s": round(wall, 1),
        "steps_per_s": round(steps / wall),
        "rss_mib_start": round(rss[0][1], 1),
        "rss_mib_end": round(rss[-1][1], 1),
        "rss_mib_profile": [(s, round(r, 1)) for s, r in rss],
        "latency_us": {q: round(float(np.percentile(lat_us, v)), 1) for q, v in pct}
        | {"max": round(float(lat_us.max()), 1)},
        "cpu_us_per_step": {q: round(float(np.percentile(cpu_us, v)), 1) for q, v in pct}
        | {"max": round(float(cpu_us.max()), 1)},
        "load_average_1min": os.getloadavg()[0],
        "drift_identical": bool(np.array_equal(first, last, equal_nan=True)),
        "drift_max_abs": float(np.nanmax(np.abs(first - last)))
        if np.isfinite(first).any()
        else 0.0,
    }
    print(json.dumps(res, indent=2))
    if args.json:  # a report is an artefact too: temporary file, then rename
        from rapt._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(res, indent=2))
    if not res["drift_identical"]:
        sys.exit("drift: the first segment scored differently at the end of the run")
    return res


if __name__ == "__main__":
    main()
