"""CPU time and wall time of 50 training updates at several torch thread counts.

    python benchmarks/bench_threads.py [--preset cpu] [--updates 50] [--threads 1 2 0]

Each count runs in a fresh subprocess (torch's thread pool is fixed once used); 0 is torch's
default (one thread per logical CPU). The machine's load average is printed beside the result,
since oversubscription only shows when other processes compete for the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = r"""
import json, os, sys, time, resource
import torch
n = int(sys.argv[1])
if n:
    torch.set_num_threads(n)
from rapt.data.synthetic import generate_oscillators
from rapt.data import split_episodes
from rapt.model import preset
from rapt.train.config import TrainConfig
from rapt.train.trainer import train_model
eps = generate_oscillators(12, 10.0, seed=1)
split = split_episodes(eps, (0.7, 0.15, 0.15), seed=0)
cfg = preset(sys.argv[2], eps.obs_dim, eps.action_dim, objective="forward_dynamics")
u = int(sys.argv[3])
tc = TrainConfig(max_updates=u, eval_every=u, threads=torch.get_num_threads())
r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
train_model(split.train, split.val, cfg, tc, progress=False)
r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
print(json.dumps({"threads": n or torch.get_num_threads(), "asked": n, "cpu_s": cpu,
                  "wall_s": w1 - w0}))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--updates", type=int, default=50)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2, 0])
    a = ap.parse_args()
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "RAPT_THREADS")}
    for n in a.threads:
        out = subprocess.run([sys.executable, "-c", CHILD, str(n), a.preset, str(a.updates)],
                             capture_output=True, text=True, env=env, check=True)
        row = json.loads(out.stdout.strip().splitlines()[-1])
        row.update(preset=a.preset, updates=a.updates, cpus=os.cpu_count(),
                   affinity=len(os.sched_getaffinity(0)), load_1min=os.getloadavg()[0])
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
