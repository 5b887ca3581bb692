"""Protocol B on the design sets: fine-tune the monitor on deployment minutes, then adapt its gates.

    python benchmarks/protocol_b_finetune_probe.py --out runs/fa --adapt-on rest
    python benchmarks/protocol_b_finetune_probe.py --out runs/fa --adapt-on all

Needs the benchmark's monitor in ``OUT/checkpoint_cpu`` (``rapt bench false-alarms --out OUT``
trains it) and reads or collects the dev sets into ``OUT/data``: the 30 deployment runs (10
minutes), 60 nominal runs and 75 faulted runs of each Protocol B domain (51011-51013 shifted,
51021-51023 mjlab). Per domain it prints, as JSON lines, the benchmark's default (gates adapted on
the 10 minutes) and the probe: the model fine-tuned (``train_model(init=...)``, its own
normalisation kept) on the first 5 minutes with the next 100 s for early stopping, calibrated on
the simulation calibration set, and its gates adapted on the last 5 minutes (``rest``) or on all
10 (``all``, the fine-tuning minutes in-sample). ``--split test8`` scores the same on a held-out
split's Protocol B sets (180 nominal and 150 faulted runs per domain), once.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path


def report(domain: str, sets: dict, monitor, cal, name: str) -> None:
    """One JSON line: the false alarms and faults caught of ``monitor`` on ``sets``."""
    from rapt.bench.false_alarms import _metrics
    from rapt.monitor.scorer import Scorer

    scorer = Scorer(monitor)
    row = {k: _metrics(monitor.require_calibration(), scorer.score_episodes(e), e) for k, e in sets.items()}
    n, f = row["nominal"], row["faulted"]
    print(json.dumps({"domain": domain, "monitor": name, "nominal_hours": n["nominal_hours"],
                      "false_alarms": n["false_alarm_events"],
                      "without_alarms_before_falls": n["standing_false_alarm_events"],
                      "by_gate": n["false_alarms_by_gate"], "caught": f["caught_after_onset"],
                      "caught_survived": f["caught_survived"],
                      "max_inflation": cal.report["adaptation"]["max_inflation"]}), flush=True)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/fa"))
    ap.add_argument("--adapt-on", choices=("rest", "all"), default="rest")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--updates", type=int, default=300)
    ap.add_argument("--domains", nargs="+", default=["shifted", "mjlab"])
    ap.add_argument("--split", default="dev", help="dev (design) or a held-out split: its Protocol B "
                    "sets (the calibration set is always the dev one, as in the benchmark)")
    args = ap.parse_args()

    from rapt.bench.false_alarms import VARIANTS, StudyConfig, load_set, plans
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.calibrate import adapt_checkpoint, calibrate_checkpoint
    from rapt.train.config import TrainConfig
    from rapt.train.trainer import train_model

    dev, split = plans(StudyConfig(), "dev"), plans(StudyConfig(), args.split)

    def load(name):
        plan = dev[name] if name == "calib" else split[name]
        return load_set(name, plan, args.out / "data", 2, log=lambda *_: None)

    ck = Checkpoint.load(args.out / "checkpoint_cpu")
    gates, declared = VARIANTS["tail+cusum, declared envelope"]
    gates = replace(gates, target_per_hour=0.1)
    calib = load("calib")
    base, _ = calibrate_checkpoint(ck, calib, gates, declared_envelope=declared)
    for domain in args.domains:
        deploy = load(f"{domain}_deploy")
        sets = {k: load(f"{domain}_{k}") for k in ("nominal", "faulted")}
        adapted, cal = adapt_checkpoint(base, deploy.select(range(30)))
        report(domain, sets, adapted, cal, "gates adapted on 10 min")
        tuned = train_model(deploy.select(range(15)), deploy.select(range(15, 20)), ck.model,
                            TrainConfig(max_updates=args.updates, lr=args.lr, eval_every=25, threads=1,
                                        patience=4), progress=False, init=ck)  # fmt: skip
        tuned, _ = calibrate_checkpoint(tuned, calib, gates, declared_envelope=declared)
        runs = range(15, 30) if args.adapt_on == "rest" else range(30)
        adapted, cal = adapt_checkpoint(tuned, deploy.select(runs))
        report(domain, sets, adapted, cal, f"fine-tuned on 5 min, gates adapted on {args.adapt_on}")


if __name__ == "__main__":
    main()
