"""The monitor behind ``rapt bench false-alarms``, varied on the design sets only.

    python benchmarks/fa_monitor_probe.py --task dance --updates 1500 6000 --seeds 0 1 --out runs/fa_dance
    python benchmarks/fa_monitor_probe.py --task dance --updates 1500 --seeds 0 1 --reference --out runs/fa_dance
    python benchmarks/fa_monitor_probe.py --task velocity --updates 2000 6000 --seeds 0 --out runs/fa

Each (updates, seed) trains the benchmark's monitor (``rapt.bench.false_alarms._train``: ``cpu``
preset, forward dynamics, one thread; seed 0 is the benchmark's own) on the dev training set,
the training seed also drawing the 15 % of validation episodes, and measures the tail-model gates with and without the CUSUM, on the declared
envelope, on the dev nominal and faulted sets: the design sets of docs/bench.md ("Design probe
after run 8"), never a held-out split. Sets are collected into ``OUT/data`` (the benchmark's
cache, so a later ``rapt bench false-alarms --out OUT`` reuses them); checkpoints go to
``OUT/probe/``. ``--reference`` adds the dance policy's motion reference (reference joint
positions and velocities at the current frame) to the observation as command channels.
One JSON line per monitor and gate set.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

GATES = ("tail, declared envelope", "tail+cusum, declared envelope")
SIZES = {"dance": dict(train=100, calib=150, dev_nominal=180, dev_faulted=120),
         "velocity": {}}  # fmt: skip
"""Set sizes of each task: those of the documented dance command; velocity's defaults."""


def with_reference(eps):
    """``eps`` with the dance policy's reference joint positions and velocities as commands."""
    from rapt.channels import ChannelSchema, ChannelSpec
    from rapt.sim.policies import _reference
    from rapt.sim.scene import JOINTS

    pos, vel, _, _ = _reference(eps.meta[0].get("policy", "ppo"))
    names = [f"ref_q_{j}" for j in JOINTS] + [f"ref_dq_{j}" for j in JOINTS]
    lo, hi = np.concatenate([pos.min(0), vel.min(0)]), np.concatenate([pos.max(0), vel.max(0)])
    specs = tuple(ChannelSpec(n, "command", axis=n.removeprefix("ref_"), group="command",
                              lo=float(a), hi=float(b)) for n, a, b in zip(names, lo, hi))  # fmt: skip
    ref = [p[:, 90:148] for p in eps.extras["policy_obs"]]  # the motion command of the policy input
    return replace(eps, obs=[np.concatenate([o, r], 1) for o, r in zip(eps.obs, ref)],
                   dim_names=list(eps.dim_names) + names,
                   channels=ChannelSchema(eps.channels.channels + specs, eps.channels.source + "+reference"))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=tuple(SIZES), default="dance")
    ap.add_argument("--updates", type=int, nargs="+", default=[1500, 6000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--reference", action="store_true", help="Dance only: the motion reference as commands.")
    ap.add_argument("--out", type=Path, default=Path("runs/fa_dance"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    from rapt.bench.false_alarms import VARIANTS, StudyConfig, _train, load_set, plans, run_variant
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.scorer import Scorer

    cfg = StudyConfig(task=args.task, protocol_b=False, **SIZES[args.task])
    dev = plans(cfg, "dev")
    view = with_reference if args.reference else (lambda e: e)
    sets = {k: view(load_set(k, dev[k], args.out / "data", args.workers, log=lambda *_: None))
            for k in ("train", "calib", "nominal", "faulted")}  # fmt: skip
    for updates in args.updates:
        for seed in args.seeds:
            name = f"{args.task}{'_reference' if args.reference else ''}_u{updates}_s{seed}"
            path = args.out / "probe" / name
            if not path.exists():
                t0 = time.time()
                _train(sets["train"], replace(cfg, max_updates=updates), seed=seed).save(path)
                print(f"# {name}: trained in {time.time() - t0:.0f} s", flush=True)
            ck = Checkpoint.load(path)
            scorer = Scorer(ck)
            scored = {k: (sets[k], scorer.score_episodes(sets[k])) for k in ("nominal", "faulted")}
            for gates in GATES:
                gc, declared = VARIANTS[gates]
                r = run_variant(ck, sets["calib"], scored, gc, declared, cfg.target_per_hour)
                n, f = r["nominal"], r["faulted"]
                print(json.dumps({
                    "monitor": name, "gates": gates, "val_nll": ck.train_config["best_val_nll"],
                    "nominal_hours": n["nominal_hours"], "false_alarms": n["false_alarm_events"],
                    "by_gate": n["false_alarms_by_gate"], "caught": f["caught_after_onset"],
                    "caught_survived": f["caught_survived"],
                    "per_fault": {k: v["caught"] for k, v in f["per_fault_caught"].items()},
                }), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
