"""CPU and wall time of offline scoring (the numpy runtime, as calibration runs it) per BLAS
thread count: ``python benchmarks/bench_threads_scoring.py``."""

from __future__ import annotations

import json
import os
import resource
import time


def main() -> None:
    from threadpoolctl import threadpool_limits

    from rapt.data.synthetic import generate_oscillators
    from rapt.model import preset
    from rapt.monitor.scorer import Scorer
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    eps = generate_oscillators(40, 10.0, seed=2)
    ckpt = train_model(eps, eps, preset("cpu", eps.obs_dim), TrainConfig(max_updates=1),
                       progress=False)
    for n in (1, 2):
        with threadpool_limits(limits=n, user_api="blas"):
            r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
            Scorer(ckpt).score_episodes(eps)
            r1, w1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        print(json.dumps({"blas_threads": n, "cpu_s": round(cpu, 2), "wall_s": round(w1 - w0, 2),
                          "episodes": len(eps), "steps": eps.n_steps,
                          "load_1min": os.getloadavg()[0]}), flush=True)


if __name__ == "__main__":
    main()
