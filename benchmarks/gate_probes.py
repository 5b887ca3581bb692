"""Design probes of the false-alarm benchmark's gates, on its design sets (docs/bench.md, runs 11-12).

    python benchmarks/gate_probes.py upper-q --splits dev test8 test9 --values 0.99 0.995 0.999
    python benchmarks/gate_probes.py cusum-floor --splits dev test9 --values 0.5 1.0 2.0
    python benchmarks/gate_probes.py staleness --splits test8

Needs the benchmark's monitor in ``OUT/checkpoint_cpu`` and its sets in ``OUT/data`` (``rapt bench
false-alarms --out OUT --split S`` collects and trains them). Every row is one JSON line:

* ``upper-q``: the score quantile deployment adaptation matches to the simulation's (default
  0.999), on the Protocol B sets of each split, both robots, gates adapted on the 10 minutes;
* ``cusum-floor``: the smallest per-channel CUSUM unit (default 0.5), on each split's walking sets;
* ``staleness``: the default adaptation with and without the staleness guard (fitted on the
  deployment minutes), on each split's Protocol B sets.

Splits named here that are held out (``test*``) become design sets once probed: say so.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path


def _setup(out: Path):
    from rapt.bench.false_alarms import VARIANTS, StudyConfig, load_set, plans
    from rapt.checkpoint import Checkpoint
    from rapt.monitor.calibrate import calibrate_checkpoint

    gates, declared = VARIANTS["tail+cusum, declared envelope"]
    gates = replace(gates, target_per_hour=0.1)
    dev = plans(StudyConfig(), "dev")
    calib = load_set("calib", dev["calib"], out / "data", 2, log=lambda *_: None)
    ck = Checkpoint.load(out / "checkpoint_cpu")
    base_ck, base = calibrate_checkpoint(ck, calib, gates, declared_envelope=declared)

    def load(split: str, name: str):
        return load_set(name, plans(StudyConfig(), split)[name], out / "data", 2, log=lambda *_: None)

    return ck, calib, gates, declared, base_ck, base, load


def _row(**kw) -> None:
    print(json.dumps(kw), flush=True)


def upper_q(out: Path, splits: list[str], values: list[float]) -> None:
    import numpy as np

    import rapt.calibrate.adapt as adapt
    from rapt.bench.false_alarms import _metrics
    from rapt.calibrate.gates import _scored_steps
    from rapt.monitor.calibrate import deployment_traces
    from rapt.monitor.scorer import Scorer

    _, calib, _, _, base_ck, base, load = _setup(out)
    sc = Scorer(base_ck)
    sim, _ = _scored_steps(sc.score_episodes(calib), base.config.warmup_steps)
    default_q = adapt.UPPER_Q
    try:
        for split in splits:
            for domain in ("shifted", "mjlab"):
                fit_on, _, _, _ = deployment_traces(base_ck, load(split, f"{domain}_deploy"))
                sets = {k: load(split, f"{domain}_{k}") for k in ("nominal", "faulted")}
                traces = {k: sc.score_episodes(e) for k, e in sets.items()}
                for q in values:
                    b = replace(base, report=base.report.with_(
                        score_qhi=np.quantile(sim, q, axis=0).tolist(),
                        mean_qhi=float(np.quantile(sim.mean(axis=1), q))))  # fmt: skip
                    adapt.UPPER_Q = q
                    cal = adapt.adapt_calibration(b, fit_on, dt=base_ck.dt)
                    n = _metrics(cal, traces["nominal"], sets["nominal"])
                    f = _metrics(cal, traces["faulted"], sets["faulted"])
                    _row(probe="upper-q", split=split, domain=domain, q=q,
                         false_alarms=n["false_alarm_events"],
                         without_alarms_before_falls=n["standing_false_alarm_events"],
                         caught=f["caught_after_onset"],
                         max_inflation=cal.report["adaptation"]["max_inflation"])  # fmt: skip
    finally:
        adapt.UPPER_Q = default_q


def cusum_floor(out: Path, splits: list[str], values: list[float]) -> None:
    from rapt.bench.false_alarms import _metrics
    from rapt.monitor.calibrate import calibrate_checkpoint
    from rapt.monitor.scorer import Scorer

    ck, calib, gates, declared, _, _, load = _setup(out)
    sc = Scorer(ck)
    sets = {(s, k): load(s, k) for s in splits for k in ("nominal", "faulted")}
    traces = {key: sc.score_episodes(e) for key, e in sets.items()}
    for floor in values:
        _, cal = calibrate_checkpoint(ck, calib, replace(gates, cusum_floor=floor),
                                      declared_envelope=declared)  # fmt: skip
        for split in splits:
            n = _metrics(cal, traces[(split, "nominal")], sets[(split, "nominal")])
            f = _metrics(cal, traces[(split, "faulted")], sets[(split, "faulted")])
            _row(probe="cusum-floor", split=split, floor=floor, nominal_hours=n["nominal_hours"],
                 false_alarms=n["false_alarm_events"], caught=f["caught_after_onset"],
                 obs_scaling=f["per_fault_caught"]["obs_scaling"]["caught"])  # fmt: skip


def staleness(out: Path, splits: list[str]) -> None:
    from rapt.bench.false_alarms import _metrics
    from rapt.monitor.calibrate import adapt_checkpoint
    from rapt.monitor.scorer import Scorer

    _, _, _, _, base_ck, _, load = _setup(out)
    for split in splits:
        for domain in ("shifted", "mjlab"):
            adapted, cal = adapt_checkpoint(base_ck, load(split, f"{domain}_deploy"))
            sc = Scorer(adapted)
            for k in ("nominal", "faulted"):
                e = load(split, f"{domain}_{k}")
                m = _metrics(cal, sc.score_episodes(e), e)
                _row(probe="staleness", split=split, domain=domain, set=k,
                     with_guard={"false_alarms": m["false_alarm_events"],
                                 "caught": m["caught_after_onset"]},
                     gates_only=m["gates_only"],
                     frozen_caught=m["per_fault_caught"].get("frozen_sensor", {}).get("caught"))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("probe", choices=("upper-q", "cusum-floor", "staleness"))
    ap.add_argument("--out", type=Path, default=Path("runs/fa"))
    ap.add_argument("--splits", nargs="+", default=["dev"])
    ap.add_argument("--values", nargs="+", type=float, default=None)
    args = ap.parse_args()
    if args.probe == "upper-q":
        upper_q(args.out, args.splits, args.values or [0.99, 0.995, 0.999])
    elif args.probe == "cusum-floor":
        cusum_floor(args.out, args.splits, args.values or [0.5, 1.0, 2.0])
    else:
        staleness(args.out, args.splits)


if __name__ == "__main__":
    main()
