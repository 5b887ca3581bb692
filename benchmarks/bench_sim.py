"""Simulation speed: simulated seconds per wall second of the harness vs a bare mj_step loop.

Run: ``python benchmarks/bench_sim.py [--seconds 60] [--task velocity]``. Rows:

- bare mj_step: the same compiled model stepped with zero torques (reset to the standing pose every
  simulated second so it stays in the same contact regime); no Python work besides the call.
- 1 process: ``Simulator.run`` episodes (sensing, noise, ONNX policy, PD at 200 Hz, recording).
- 2 workers: ``collect(workers=2)`` over the same total simulated time, process start included.

The overhead ratio is bare rate / row rate (1.0 would be a free harness).
"""

from __future__ import annotations

import argparse
import time


def bare_rate(seconds: float) -> float:
    import mujoco

    from rapt.sim.scene import DEFAULT_POSE, PHYSICS_DT, build_g1
    from rapt.sim.start import place_on_floor

    g1 = build_g1()
    m = g1.model
    d = mujoco.MjData(m)
    d.qpos[g1.qpos_adr] = DEFAULT_POSE
    place_on_floor(g1, m, d)
    start_q, start_v = d.qpos.copy(), d.qvel.copy()
    n = int(seconds / PHYSICS_DT)
    t0 = time.perf_counter()
    for k in range(n):
        if k % 200 == 0:
            d.qpos[:], d.qvel[:] = start_q, start_v
        mujoco.mj_step(m, d)
    return seconds / (time.perf_counter() - t0)


def harness_rate(task: str, seconds: float, episode_s: float) -> float:
    from rapt.sim import Simulator

    sim = Simulator(task, "ppo")
    done, t0, seed = 0.0, time.perf_counter(), 0
    while done < seconds:
        rec = sim.run(seed, seconds=episode_s)
        done += len(rec.obs) * 0.02
        seed += 1
    return done / (time.perf_counter() - t0)


def collect_rate(task: str, seconds: float, episode_s: float, workers: int) -> float:
    from rapt.sim.collect import collect

    n = max(workers, round(seconds / episode_s))
    t0 = time.perf_counter()
    eps = collect(task, "ppo", episodes=n, seconds=episode_s, workers=workers, progress=False)
    return eps.n_steps * 0.02 / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="velocity", choices=("velocity", "dance"))
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per row")
    ap.add_argument("--episode", type=float, default=10.0, help="episode length (s)")
    args = ap.parse_args()
    bare = bare_rate(min(args.seconds, 30.0))
    rows = [
        ("bare mj_step loop (same model)", bare),
        ("1 process, closed loop", harness_rate(args.task, args.seconds, args.episode)),
        ("2 workers, collect()", collect_rate(args.task, args.seconds, args.episode, 2)),
    ]
    print(f"task={args.task} policy=ppo, {args.seconds:.0f} simulated s per harness row")
    print(f"{'configuration':34s} {'sim s / wall s':>15s} {'overhead vs bare':>17s}")
    for name, rate in rows:
        print(f"{name:34s} {rate:15.1f} {bare / rate:16.2f}x")


if __name__ == "__main__":
    main()
